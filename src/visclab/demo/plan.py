"""What the demo runs: its two tasks, its folders, and how the budget is shared out.

The plan is sized from a :class:`~visclab.demo.probe.MachineProbe` taken at the start, so
the same budget holds on an idle machine and on one with a core kept busy: the number of
recorded repetitions is chosen so that recording and building take at most
:data:`DATA_SHARE` of the budget, and what is left after the evaluation's reserve is the
training's, guaranteed (:meth:`DemoSizing.training_s`). On a machine too slow for
:data:`MIN_REPETITIONS` inside the budget's allowance the floor comes down, never below
:data:`DEADLINE_MIN_REPETITIONS` (:func:`least_repetitions`).

The episodes that fit are shared by :attr:`DemoTask.repetition_weight`: the regression
task's repetitions are weighted 1.5 × the classification task's before each is kept within
:data:`MIN_REPETITIONS`–:data:`MAX_REPETITIONS` (so at the floor the ratio is smaller).
The clip heads, which carry the targets, gain from more videos per glycerol level and not
from a longer-trained autoencoder, so the data get the larger share (benchmarks/README.md,
"The data share").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from visclab.demo.probe import MachineProbe

DEFAULT_BUDGET_S = 18 * 60
DATA_SHARE = 0.65
# What follows the training budget (the heads past the autoencoders' share, evaluating
# both runs, the real videos and the .rrd), kept as a cost at a reference fp32 rate and
# scaled by this machine's: benchmarks/README.md, "The evaluation's reserve".
CLIP_HEAD_MOTION_S = 16.0
CLIP_HEAD_SNAPSHOTS_S = 38.0
CLIP_HEAD_REGRESSION_MOTION_S = 30.0
RESERVE_REFERENCE_S = (
    93.0 + CLIP_HEAD_MOTION_S + CLIP_HEAD_SNAPSHOTS_S + CLIP_HEAD_REGRESSION_MOTION_S
) * 1.2
RESERVE_REFERENCE_WINDOWS_PER_S = 61.0
MIN_EVALUATION_RESERVE_S = 45.0
OVERRUN_ALLOWANCE_S = 120.0  # how far past the budget a run may go (18 min → 20 min)
MIN_TRAINING_S = 60.0
MIN_REPETITIONS = 12
# Where the machine turns slower than the probe measured, recording stops between
# repetition rounds so that the data stages end near their estimate (5 % over at most),
# and training keeps its time; never below this many repetitions, the fewest that still
# give every sample 2 test and 2 validation videos at the 20 % fractions.
DEADLINE_MIN_REPETITIONS = 10
DATA_OVERRUN = 1.05
MAX_REPETITIONS = 24
GIVEN_MAX_REPETITIONS = 999  # the most a session plan takes (``record --repetitions``)
DEMO_ARCH = "compact"
DEMO_BATCH_SIZE = 32
TEST_FRACTION = 0.2
VAL_FRACTION = 0.2


@dataclass(frozen=True)
class DemoTask:
    """One of the paper's two experiments as the demo runs it."""

    name: str  # "classification" | "regression"
    protocol_file: str
    samples: int
    share_of_training: float
    repetition_weight: float = 1.0


# The regression task gets the larger share of training: its clip head gains from a longer
# autoencoder where the classification one does not (benchmarks/README.md, "The training
# shares").
TASKS = (
    DemoTask("classification", "classification-5-fluids.yaml", 5, 0.35),
    DemoTask("regression", "regression-glycerol-8.yaml", 8, 0.65, repetition_weight=1.5),
)


@dataclass
class DemoPlan:
    root: Path = Path(".")
    budget_s: float = DEFAULT_BUDGET_S
    resolution: tuple[int, int] = (640, 480)
    full: bool = False
    fresh: bool = False
    workers: int = 2
    device: str = "auto"
    arch: str = DEMO_ARCH
    repetitions: int | None = None  # None: sized by the probe
    real_masks: Path | None = None
    tasks: tuple[DemoTask, ...] = field(default=TASKS)
    # Seconds of the budget already used when the demo starts: a wrapper's install and
    # start-up (`make demo` passes its own start), so the budget holds for what its user times.
    spent_before_s: float = 0.0

    @property
    def sessions_dir(self) -> Path:
        return self.root / "sessions"

    @property
    def datasets_dir(self) -> Path:
        return self.root / "datasets"

    @property
    def run_root(self) -> Path:
        return self.root / "runs" / "demo"

    def session_id(self, task: DemoTask) -> str:
        return f"demo-{task.name}"

    def dataset_dir(self, task: DemoTask) -> Path:
        return self.datasets_dir / f"demo-{task.name}"

    @property
    def real_dataset_dir(self) -> Path:
        return self.datasets_dir / "demo-real-masks"

    def run_dir(self, task: DemoTask) -> Path:
        return self.run_root / task.name


@dataclass(frozen=True)
class DemoSizing:
    """The plan's numbers, with the measured costs that chose them. ``repetitions``:
    per task name."""

    repetitions: dict[str, int]
    episode_s: float
    data_s: float
    training_s: float
    threads: int
    bf16: bool
    windows_per_s: float
    why: str
    channels_last: bool = False
    ends_late: str = ""  # why the run cannot end inside the allowance on this machine, if so
    reserve_s: float = RESERVE_REFERENCE_S  # kept after training (evaluation_reserve_s)


def evaluation_reserve_s(probe: MachineProbe) -> float:
    """The seconds kept after the training budget on the machine ``probe`` measured."""
    fp32 = [speed.windows_per_s for speed in probe.training if not speed.bf16]
    windows_per_s = max(fp32, default=0.0) or probe.best.windows_per_s
    if windows_per_s <= 0:
        return RESERVE_REFERENCE_S
    return max(
        RESERVE_REFERENCE_S * RESERVE_REFERENCE_WINDOWS_PER_S / windows_per_s,
        MIN_EVALUATION_RESERVE_S,
    )


def spent_s(plan: DemoPlan, probe: MachineProbe) -> float:
    """The budget used by the end of the probe: what came before the demo, and the probe."""
    return plan.spent_before_s + probe.probe_s


def data_limit_s(plan: DemoPlan, probe: MachineProbe) -> float:
    """The most the data stages (recording and building) may take so that the least
    training and the evaluation's reserve still end inside the budget's allowance."""
    return (
        plan.budget_s
        + OVERRUN_ALLOWANCE_S
        - spent_s(plan, probe)
        - MIN_TRAINING_S
        - evaluation_reserve_s(probe)
    )


def least_repetitions(plan: DemoPlan, probe: MachineProbe) -> int:
    """:data:`MIN_REPETITIONS`, or fewer (never below :data:`DEADLINE_MIN_REPETITIONS`)
    where that many of every task would not fit in :func:`data_limit_s` on this machine."""
    per_repetition_s = probe.episode_s(plan.workers) * sum(task.samples for task in plan.tasks)
    fits = math.floor(data_limit_s(plan, probe) / per_repetition_s)
    return min(MIN_REPETITIONS, max(DEADLINE_MIN_REPETITIONS, fits))


def size_plan(plan: DemoPlan, probe: MachineProbe) -> DemoSizing:
    """Repetitions and the training time for ``plan`` on the machine ``probe`` measured."""
    episode_s = probe.episode_s(plan.workers)
    if plan.repetitions is not None:
        repetitions = {task.name: plan.repetitions for task in plan.tasks}
        why = "given with --repetitions"
    else:
        usable_s = max(plan.budget_s - plan.spent_before_s, 0.0)
        affordable = math.floor(usable_s * DATA_SHARE / episode_s)
        weighted = sum(task.samples * task.repetition_weight for task in plan.tasks)
        base = affordable / weighted
        least = least_repetitions(plan, probe)
        repetitions = {
            task.name: min(max(math.floor(base * task.repetition_weight), least), MAX_REPETITIONS)
            for task in plan.tasks
        }
        weights = ", ".join(
            f"{task.name} × {task.repetition_weight:g}"
            for task in plan.tasks
            if task.repetition_weight != 1.0
        )
        why = (
            f"{affordable} episodes fit in {DATA_SHARE:.0%} of the budget"
            + (
                f" left after the {plan.spent_before_s:.0f} s spent before the demo began"
                if plan.spent_before_s
                else ""
            )
            + f" at {episode_s:.2f} s per episode recorded and built, shared by repetition weight"
            f"{' (' + weights + ')' if weights else ''}; each kept within "
            f"{least}–{MAX_REPETITIONS}"
            + (
                f" (the floor lowered from {MIN_REPETITIONS}: that many would end past the "
                "budget's allowance on this machine)"
                if least < MIN_REPETITIONS
                else ""
            )
        )
    data_s = sum(repetitions[task.name] * task.samples for task in plan.tasks) * episode_s
    ends_late = _ends_late(plan, probe, repetitions, data_s)
    best = probe.best
    reserve_s = evaluation_reserve_s(probe)
    return DemoSizing(
        repetitions=repetitions,
        episode_s=episode_s,
        data_s=data_s,
        training_s=max(plan.budget_s - data_s - reserve_s - spent_s(plan, probe), MIN_TRAINING_S),
        reserve_s=reserve_s,
        threads=best.threads,
        bf16=best.bf16,
        windows_per_s=best.windows_per_s,
        why=why + (f"; {ends_late}" if ends_late else ""),
        channels_last=best.channels_last,
        ends_late=ends_late,
    )


def _ends_late(
    plan: DemoPlan, probe: MachineProbe, repetitions: dict[str, int], data_s: float
) -> str:
    """Why the run will end past the budget's allowance (``data_s`` over
    :func:`data_limit_s`), or "" when it fits."""
    overrun_s = data_s - data_limit_s(plan, probe)
    if overrun_s <= 0:
        return ""
    limit_s = plan.budget_s + OVERRUN_ALLOWANCE_S
    cause = (
        "the repetitions given"
        if plan.repetitions is not None
        else f"{min(repetitions.values())} repetitions, the fewest that leave every sample 2 "
        "test and 2 validation videos"
    )
    return (
        f"the whole run is estimated at {(limit_s + overrun_s) / 60:.1f} min with {cause}, "
        f"past the budget's allowance ({limit_s / 60:.0f} min) on this machine: it will end late"
    )


def recording_time_s(plan: DemoPlan, sizing: DemoSizing, probe: MachineProbe) -> float | None:
    """How long the recording may take (from the end of the probe) before its sessions
    stop between repetitions: the data stages' estimate with :data:`DATA_OVERRUN`, less
    the planned episodes' estimated build, and never so long that the build, the least
    training, and the evaluation would end past the budget's allowance (a machine too slow
    for :data:`MIN_REPETITIONS` then records fewer, down to the deadline's floor). None
    with repetitions given (``--repetitions``: never cut)."""
    if plan.repetitions is not None:
        return None
    episodes = sum(sizing.repetitions[task.name] * task.samples for task in plan.tasks)
    build_s = episodes * probe.build_share_s(plan.workers)
    return min(sizing.data_s * DATA_OVERRUN, data_limit_s(plan, probe)) - build_s


def repetitions_text(repetitions: dict[str, int]) -> str:
    """Repetitions per task, in words ("12 classification / 18 regression repetitions")."""
    if len(set(repetitions.values())) == 1:
        return f"{next(iter(repetitions.values()))} repetitions"
    return " / ".join(f"{count} {name}" for name, count in repetitions.items()) + " repetitions"

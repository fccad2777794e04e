"""What the demo runs: its two tasks, its folders, and how the budget is shared out.

The plan is sized from a :class:`~visclab.demo.probe.MachineProbe` taken at the start, so
the same budget holds on an idle machine and on one with a core kept busy: the number of
recorded repetitions is chosen so that recording and building take at most
:data:`DATA_SHARE` of the budget, and what is left after the evaluation's reserve is the
training's, guaranteed (:meth:`DemoSizing.training_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from visclab.demo.probe import MachineProbe

DEFAULT_BUDGET_S = 18 * 60
DATA_SHARE = 0.55
# The classifier and the two clip heads (latents of every train and validation window,
# their fits), evaluating both runs, the real videos, the .rrd: 130 s measured on
# 2026-12-21 (34 + 26 + 26 + 33 + 9 + 2 s), with a margin.
EVALUATION_RESERVE_S = 150.0
OVERRUN_ALLOWANCE_S = 120.0  # how far past the budget a run may go (18 min → 20 min)
MIN_TRAINING_S = 60.0
MIN_REPETITIONS = 12
MAX_REPETITIONS = 24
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


TASKS = (
    DemoTask("classification", "classification-5-fluids.yaml", 5, 0.5),
    DemoTask("regression", "regression-glycerol-8.yaml", 8, 0.5),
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
    """The plan's numbers, with the measured costs that chose them."""

    repetitions: int
    episode_s: float
    data_s: float
    training_s: float
    threads: int
    bf16: bool
    windows_per_s: float
    why: str
    channels_last: bool = False


def size_plan(plan: DemoPlan, probe: MachineProbe) -> DemoSizing:
    """Repetitions and the training time for ``plan`` on the machine ``probe`` measured."""
    episode_s = probe.episode_s(plan.workers)
    episodes_per_repetition = sum(task.samples for task in plan.tasks)
    if plan.repetitions is not None:
        repetitions = plan.repetitions
        why = "given with --repetitions"
    else:
        affordable = math.floor(plan.budget_s * DATA_SHARE / (episodes_per_repetition * episode_s))
        repetitions = min(max(affordable, MIN_REPETITIONS), MAX_REPETITIONS)
        why = (
            f"{affordable} repetitions fit in {DATA_SHARE:.0%} of the budget at "
            f"{episode_s:.2f} s per episode recorded and built; kept within "
            f"{MIN_REPETITIONS}–{MAX_REPETITIONS}"
        )
    data_s = repetitions * episodes_per_repetition * episode_s
    best = probe.best
    return DemoSizing(
        repetitions=repetitions,
        episode_s=episode_s,
        data_s=data_s,
        training_s=max(
            plan.budget_s - data_s - EVALUATION_RESERVE_S - probe.probe_s, MIN_TRAINING_S
        ),
        threads=best.threads,
        bf16=best.bf16,
        windows_per_s=best.windows_per_s,
        why=why,
        channels_last=best.channels_last,
    )

"""``visclab demo``: the whole chain on the simulated lab, within a time budget.

Probe the machine → size the plan → record a simulated session of each of the paper's
protocols → build both datasets (train / validation / test by video) → train the
autoencoders and heads (selection on validation only) → evaluate once on the test videos
→ the sim-trained classifier on the real mask videos → one report, one episode as
``.rrd``. Every stage reuses what an earlier run left (``--fresh`` starts over).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.rule import Rule

from visclab.atomic_file import check_writable, make_dirs, write_json_atomic
from visclab.demo import stages
from visclab.demo.plan import (
    DEADLINE_MIN_REPETITIONS,
    GIVEN_MAX_REPETITIONS,
    MIN_TRAINING_S,
    OVERRUN_ALLOWANCE_S,
    DemoPlan,
    DemoSizing,
    recording_time_s,
    repetitions_text,
    size_plan,
)
from visclab.demo.probe import MachineProbe, probe_machine
from visclab.demo.stages import DemoError, RealVideoResult, check_real_masks, holds_mask_videos

__all__ = ["DemoError", "DemoPlan", "DemoResult", "register", "run_demo"]

DEFAULT_REAL_MASKS = Path("..") / "shared" / "data" / "vid2visc-masks"  # beside a checkout


@dataclass
class DemoResult:
    report: Path
    rrd: Path | None
    stage_seconds: dict[str, float] = field(default_factory=dict)


def _finite_minutes(value: float) -> float:
    """NaN passes a range check (every comparison with it is false): refuse it here."""
    if not math.isfinite(value):
        raise typer.BadParameter(f"{value} is not a number of minutes")
    return value


# How far back --started-at may lie: a wrapper's install and start-up, not a stale value
# (a start past the budget is accepted: the plan then says the run ends late).
STARTED_AT_MAX_AGO_S = 24 * 3600.0
STARTED_AT_CLOCK_SLACK_S = 5.0
BEFORE_THE_DEMO = "before the demo (install, start-up)"


def _started_at(value: float | None) -> float | None:
    """A Unix time within the last day (a little ahead allowed for clock granularity)."""
    if value is None:
        return None
    ago_s = time.time() - value
    if not math.isfinite(value) or not -STARTED_AT_CLOCK_SLACK_S <= ago_s <= STARTED_AT_MAX_AGO_S:
        raise typer.BadParameter(
            f"{value} is not a Unix time in the last day: --started-at is the moment a "
            "wrapper such as `make demo` began (`date +%s`)"
        )
    return value


class _Stopwatch:
    """The run's clock, started ``spent_before_s`` before the demo itself."""

    def __init__(self, budget_s: float, spent_before_s: float = 0.0) -> None:
        self.start = time.monotonic() - spent_before_s
        self.budget_s = budget_s
        self.stages: dict[str, float] = {}
        if spent_before_s > 0:
            self.stages[BEFORE_THE_DEMO] = spent_before_s

    def elapsed_s(self) -> float:
        return time.monotonic() - self.start

    def left_s(self) -> float:
        return self.budget_s - self.elapsed_s()

    def record(self, stage: str, began: float) -> None:
        self.stages[stage] = time.monotonic() - began


def run_demo(plan: DemoPlan, console: Console | None = None) -> DemoResult:
    """Run every stage of the demo; return where the report and the .rrd are."""
    # Lazy: `visclab --help` must not load cv2 or safetensors etc.
    from visclab.demo.report import write_report
    from visclab.models.run import Run

    console = console or Console()
    watch = _Stopwatch(plan.budget_s, plan.spent_before_s)
    _check_before_work(plan, console)
    probe, sizing = _probe(plan, watch, console)
    sessions = _record_sessions(plan, probe, sizing, watch, console)
    recording_notes = [
        note for task in plan.tasks if (note := stages.recording_note(task, sessions[task.name]))
    ]
    for task in plan.tasks:
        began = time.monotonic()
        console.print(Rule(f"2 · build the {task.name} dataset from its logs"))
        stages.build(plan, task, sessions[task.name], console)
        watch.record(f"build {task.name}", began)
    _train_models(plan, sizing, watch, console)
    task_reports, real, rrd = _evaluate_and_show(plan, sessions, watch, console)
    configs = {task.name: Run.open(plan.run_dir(task)).record for task in plan.tasks}
    report = write_report(
        plan,
        probe,
        sizing,
        configs,
        task_reports,
        watch.stages,
        watch.elapsed_s(),
        real,
        rrd,
        recording_notes=recording_notes,
    )
    write_json_atomic(
        plan.run_root / "plan.json", {"probe": probe.to_dict(), "sizing": sizing.__dict__}
    )
    _print_summary(plan, sessions, report, rrd, watch, console)
    return DemoResult(report=report, rrd=rrd, stage_seconds=watch.stages)


def _check_before_work(plan: DemoPlan, console: Console) -> None:
    """Every check that can fail without any work done: the device, the root, the real
    videos; then clear the outputs of a ``--fresh`` run."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models.device import resolve_device

    resolve_device(plan.device)  # an unusable --device fails before anything runs
    check_writable(plan.root)  # one message for a read-only or full --root, before any work
    if plan.real_masks is not None:
        check_real_masks(plan.real_masks)
    if plan.fresh:
        stages.remove_outputs(plan, console)
    make_dirs(plan.run_root)


def _probe(plan: DemoPlan, watch: _Stopwatch, console: Console) -> tuple[MachineProbe, DemoSizing]:
    """Measure this machine and size the demo to its budget."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models.architecture import named_architecture

    began = time.monotonic()
    console.print(Rule("0 · probe this machine"))
    probe = probe_machine(
        named_architecture(plan.arch),
        batch_size=stages.DEMO_BATCH_SIZE,
        resolution=plan.resolution,
        protocol=stages.protocol_path(plan.tasks[0].protocol_file),
        scratch=plan.run_root,
        device=plan.device,
    )
    sizing = size_plan(plan, probe)
    watch.record("probe", began)
    console.print(
        f"training {sizing.windows_per_s:.0f} windows/s ({sizing.threads} threads, "
        f"{'bf16' if sizing.bf16 else 'fp32'}"
        f"{', channels_last_3d' if sizing.channels_last else ''}); "
        f"{sizing.episode_s:.2f} s per episode → "
        f"{repetitions_text(sizing.repetitions)}, {sizing.training_s / 60:.1f} min of training",
        highlight=False,
    )
    if sizing.ends_late:
        console.print(f"[yellow]{sizing.ends_late}[/yellow]", highlight=False)
    return probe, sizing


def _record_sessions(
    plan: DemoPlan, probe: MachineProbe, sizing: DemoSizing, watch: _Stopwatch, console: Console
) -> dict[str, Path]:
    """Record each task's session on the simulated lab, within the recording deadline."""
    # Lazy: `visclab --help` must not load protobuf.
    from visclab.collection.session_runner import RoundDeadline

    recording_s = recording_time_s(plan, sizing, probe)
    deadline = (
        None
        if recording_s is None
        else RoundDeadline(time.monotonic() + recording_s, DEADLINE_MIN_REPETITIONS)
    )
    sessions: dict[str, Path] = {}
    for task in plan.tasks:
        began = time.monotonic()
        console.print(Rule(f"1 · record the {task.name} session (simulated lab)"))
        sessions[task.name] = stages.record(
            plan, task, sizing.repetitions[task.name], console, deadline
        )
        watch.record(f"record {task.name}", began)
    return sessions


def _train_models(plan: DemoPlan, sizing: DemoSizing, watch: _Stopwatch, console: Console) -> None:
    """Train each task's models on its share of the training time.

    Training keeps the time the plan guaranteed it, or more when the data stages ran
    faster than estimated, but never so much that the run would pass the budget by more
    than the allowance; each task gets its share of it whatever the other one took."""
    training_s = min(
        max(sizing.training_s, watch.left_s() - sizing.reserve_s),
        max(watch.left_s() + OVERRUN_ALLOWANCE_S - sizing.reserve_s, MIN_TRAINING_S),
    )
    shares = sum(t.share_of_training for t in plan.tasks)
    for task in plan.tasks:
        began = time.monotonic()
        share_s = training_s * task.share_of_training / shares
        console.print(Rule(f"3 · train on {task.name} ({share_s / 60:.1f} min budget)"))
        stages.train(plan, task, sizing, share_s, console)
        watch.record(f"train {task.name}", began)


def _evaluate_and_show(
    plan: DemoPlan, sessions: dict[str, Path], watch: _Stopwatch, console: Console
) -> tuple[dict[str, Path], list[RealVideoResult] | None, Path | None]:
    """Evaluate each run on its test videos (once), run them on the real videos, and save
    one episode as a Rerun recording."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models import evaluate

    began = time.monotonic()
    console.print(Rule("4 · evaluate on the test videos, once"))
    task_reports = {
        task.name: evaluate(plan.run_dir(task), device=plan.device) for task in plan.tasks
    }
    watch.record("evaluate", began)
    began = time.monotonic()
    console.print(Rule("5 · the sim-trained models on real mask videos"))
    real = stages.real_videos(plan, console)
    watch.record("real videos", began)
    began = time.monotonic()
    rrd = stages.save_rrd(plan, sessions[plan.tasks[0].name], console)
    watch.record("save .rrd", began)
    return task_reports, real, rrd


def _print_summary(
    plan: DemoPlan,
    sessions: dict[str, Path],
    report: Path,
    rrd: Path | None,
    watch: _Stopwatch,
    console: Console,
) -> None:
    console.print(Rule("done"))
    console.print(f"finished in {watch.elapsed_s() / 60:.1f} min", highlight=False)
    console.print(f"report:   {report}", highlight=False)
    for task in plan.tasks:
        console.print(
            f"{task.name}: session {sessions[task.name]}, dataset {plan.dataset_dir(task)}, "
            f"run {plan.run_dir(task)}",
            highlight=False,
        )
    first = plan.tasks[0]
    some_log = next(iter(sorted((sessions[first.name] / "episodes").glob("*.mcap"))), None)
    console.print("\nnext steps:")
    if rrd is not None:
        console.print(f"  rerun {rrd}                      # open the saved episode in Rerun")
    if some_log is not None:
        console.print(f"  visclab view {some_log}   # one episode, straight from its log")
        console.print(f"  visclab info {some_log}")
    console.print(
        f"  visclab build-dataset {sessions[first.name]} --out {plan.dataset_dir(first)}-v2"
        "   # rebuild the dataset"
    )
    console.print(
        f"  visclab train autoencoder {plan.dataset_dir(first)} --out runs/{first.name}-v2"
        "   # retrain"
    )
    console.print(f"  visclab evaluate {plan.run_dir(first)}")


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_command(
        fresh: Annotated[
            bool,
            typer.Option(
                "--fresh",
                help="start over: remove what an earlier demo recorded, built and trained",
            ),
        ] = False,
        full: Annotated[
            bool,
            typer.Option(
                "--full", help="also train the frozen and unpretrained regression schemes"
            ),
        ] = False,
        budget_min: Annotated[
            float,
            typer.Option(
                "--budget-min",
                min=3.0,
                max=600.0,
                callback=_finite_minutes,
                help="time budget in minutes (3–600)",
            ),
        ] = 18.0,
        repetitions: Annotated[
            int | None,
            typer.Option(
                "--repetitions",
                min=5,
                max=GIVEN_MAX_REPETITIONS,
                help="repetitions per sample (default: sized by the probe)",
            ),
        ] = None,
        device: Annotated[
            str, typer.Option("--device", help="auto (CUDA when present), cpu or cuda")
        ] = "auto",
        real_masks: Annotated[
            Path | None,
            typer.Option(
                "--real-masks",
                help="real mask videos for the sim-to-real check (default: "
                "../shared/data/vid2visc-masks when present)",
            ),
        ] = None,
        root: Annotated[
            Path, typer.Option("--root", help="folder for sessions/, datasets/ and runs/")
        ] = Path("."),
        started_at: Annotated[
            float | None,
            typer.Option(
                "--started-at",
                callback=_started_at,
                help="Unix time the run's clock starts from (default: now); `make demo` "
                "passes its own start, so the budget and the report count its install",
            ),
        ] = None,
    ) -> None:
        """Run the whole chain on the simulated lab: record, build, train, evaluate, report."""
        spent_before_s = 0.0 if started_at is None else max(time.time() - started_at, 0.0)
        if real_masks is None and holds_mask_videos(DEFAULT_REAL_MASKS):
            real_masks = DEFAULT_REAL_MASKS
        plan = replace(
            DemoPlan(),
            root=root,
            budget_s=budget_min * 60,
            full=full,
            fresh=fresh,
            device=device,
            repetitions=repetitions,
            real_masks=real_masks,
            spent_before_s=spent_before_s,
        )
        run_demo(plan)

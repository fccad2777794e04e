"""``visclab demo``: the whole chain on the simulated lab, within a time budget.

Record a simulated session of each of the paper's protocols → build both datasets →
train the autoencoders and heads → evaluate → one report, one episode as ``.rrd``.
Every stage reuses what an earlier run left (``--fresh`` starts over), so the demo can be
interrupted and re-run. Time left is shared out to the training stages as it goes.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.rule import Rule

from visclab.errors import VisclabError

REPO_PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"

PAPER_WINDOW_ACCURACY = 0.971
MEDIAN_RELATIVE_ERROR_TARGET = 0.10


class DemoError(VisclabError):
    """The demo cannot go on (a stage failed); the message names the stage and what to do."""


@dataclass(frozen=True)
class DemoTask:
    """One of the paper's two experiments as the demo runs it."""

    name: str  # "classification" | "regression"
    protocol_file: str
    repetitions: int
    share_of_training: float  # of the training time left


@dataclass
class DemoPlan:
    root: Path = Path(".")
    budget_s: float = 18 * 60
    resolution: tuple[int, int] = (640, 480)
    full: bool = False
    fresh: bool = False
    workers: int = 2
    tasks: tuple[DemoTask, ...] = (
        DemoTask("classification", "classification-5-fluids.yaml", 8, 0.45),
        DemoTask("regression", "regression-glycerol-8.yaml", 8, 0.55),
    )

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

    def run_dir(self, task: DemoTask) -> Path:
        return self.run_root / task.name


@dataclass
class DemoResult:
    report: Path
    rrd: Path | None
    stage_seconds: dict[str, float] = field(default_factory=dict)


class _Stopwatch:
    def __init__(self, budget_s: float) -> None:
        self.start = time.monotonic()
        self.budget_s = budget_s
        self.stages: dict[str, float] = {}

    def elapsed_s(self) -> float:
        return time.monotonic() - self.start

    def left_s(self) -> float:
        return self.budget_s - self.elapsed_s()

    def record(self, stage: str, began: float) -> None:
        self.stages[stage] = time.monotonic() - began


def run_demo(plan: DemoPlan, console: Console | None = None) -> DemoResult:
    """Run every stage of the demo; return where the report and the .rrd are."""
    console = console or Console()
    watch = _Stopwatch(plan.budget_s)
    if plan.fresh:
        _remove_outputs(plan, console)
    plan.run_root.mkdir(parents=True, exist_ok=True)

    sessions: dict[str, Path] = {}
    for task in plan.tasks:
        began = time.monotonic()
        console.print(Rule(f"1 · record the {task.name} session (simulated lab)"))
        sessions[task.name] = _record(plan, task, console)
        watch.record(f"record {task.name}", began)

    for task in plan.tasks:
        began = time.monotonic()
        console.print(Rule(f"2 · build the {task.name} dataset from its logs"))
        _build(plan, task, sessions[task.name], console)
        watch.record(f"build {task.name}", began)

    reserve_s = 120.0  # evaluation, report and .rrd
    training_s = max(watch.left_s() - reserve_s, 120.0)
    for task in plan.tasks:
        began = time.monotonic()
        share_s = training_s * task.share_of_training
        console.print(Rule(f"3 · train on {task.name} ({share_s / 60:.1f} min budget)"))
        _train(plan, task, share_s, console)
        watch.record(f"train {task.name}", began)

    began = time.monotonic()
    console.print(Rule("4 · evaluate, report and save one episode for Rerun"))
    task_reports = {}
    for task in plan.tasks:
        from visclab.models import evaluate

        task_reports[task.name] = evaluate(plan.run_dir(task))
    rrd = _save_rrd(plan, sessions[plan.tasks[0].name], console)
    watch.record("evaluate + report", began)
    report = _write_report(plan, task_reports, watch, rrd)
    _print_summary(plan, sessions, report, rrd, watch, console)
    return DemoResult(report=report, rrd=rrd, stage_seconds=watch.stages)


def _remove_outputs(plan: DemoPlan, console: Console) -> None:
    for task in plan.tasks:
        for path in (
            plan.sessions_dir / plan.session_id(task),
            plan.dataset_dir(task),
        ):
            if path.exists():
                console.print(f"--fresh: removing {path}")
                shutil.rmtree(path)
    if plan.run_root.exists():
        console.print(f"--fresh: removing {plan.run_root}")
        shutil.rmtree(plan.run_root)


def _record(plan: DemoPlan, task: DemoTask, console: Console) -> Path:
    from visclab.collection import record_session

    session_id = plan.session_id(task)
    session_dir = plan.sessions_dir / session_id
    resume = session_id if (session_dir / "session.json").exists() else None
    if resume and _session_complete(session_dir):
        console.print(f"reusing the recorded session {session_dir}")
        return session_dir
    result = record_session(
        REPO_PROTOCOLS / task.protocol_file,
        robot="sim",
        camera="sim",
        out=plan.sessions_dir,
        repetitions=task.repetitions,
        resume=resume,
        fast=True,
        yes=True,
        resolution=plan.resolution,
        console=console,
        session_id=None if resume else session_id,
    )
    if not result.complete:
        raise DemoError(
            f"the {task.name} session {result.session_dir} has unrecorded episodes "
            f"({', '.join(result.failed) or 'see session.json'}); run `visclab demo` again "
            "to retry them, or `visclab demo --fresh` to start over"
        )
    return result.session_dir


def _session_complete(session_dir: Path) -> bool:
    from visclab.collection.manifest import SessionManifest

    counts = SessionManifest.load(session_dir).counts()
    return counts["recorded"] > 0 and counts["recorded"] == sum(counts.values())


def _build(plan: DemoPlan, task: DemoTask, session_dir: Path, console: Console) -> None:
    from visclab.processing import DatasetStore, build_dataset

    out = plan.dataset_dir(task)
    if (out / "manifest.json").exists():
        store = DatasetStore.open(out)
        console.print(f"reusing the dataset {out} ({len(store.videos)} videos)")
        return
    store = build_dataset([session_dir], out, workers=plan.workers, test_fraction=0.2, seed=0)
    console.print(f"built {out}: {len(store.videos)} videos")


def _demo_training(**overrides: Any) -> Any:
    """The demo's CPU-sized training settings (the paper's are for 300 GPU epochs):
    small batches at a higher rate, every 4th window, bf16, stopped by the time budget."""
    from visclab.models import TrainConfig

    base = {"epochs": 300, "batch_size": 32, "lr": 1e-3, "window_stride": 4,
            "val_max_windows": 1024, "amp": True, "seed": 0}
    return TrainConfig(**{**base, **overrides})


def _train(plan: DemoPlan, task: DemoTask, budget_s: float, console: Console) -> None:
    from visclab.models import train_autoencoder, train_classifier, train_regressor

    run = plan.run_dir(task)
    pretrained = (run / "autoencoder.safetensors").exists()
    schemes = ["unfrozen", "frozen", "unpretrained"] if plan.full else ["unfrozen"]
    # Classification trains only the autoencoder (the head is a quick logistic regression);
    # regression gives most of its time to fine-tuning the encoder with the head.
    ae_share = 0.4 if task.name == "regression" else 0.92
    if task.name == "regression" and plan.full:
        ae_share = 0.3
    if pretrained:
        console.print(f"reusing the trained autoencoder in {run}")
    else:
        train_autoencoder(
            plan.dataset_dir(task),
            run,
            _demo_training(time_budget_s=budget_s * ae_share),
            resume=(run / "config.json").exists(),
            console=console,
        )
    if task.name == "classification":
        train_classifier(run, window_stride=2)
        return
    head_budget_s = budget_s * (1 - ae_share) / len(schemes)
    for scheme in schemes:
        if (run / f"regressor-{scheme}.safetensors").exists():
            console.print(f"reusing the {scheme} regressor in {run}")
            continue
        head_config = _demo_training(
            epochs=200, lr=3e-4, time_budget_s=head_budget_s, augment=False
        )
        train_regressor(run, scheme, head_config, target="log_cp", force=True, console=console)


def _save_rrd(plan: DemoPlan, session_dir: Path, console: Console) -> Path | None:
    from visclab.logging.rerun_view import save_recordings

    episodes = sorted((session_dir / "episodes").glob("*.mcap"))
    if not episodes:
        return None
    target = plan.run_root / "episode.rrd"
    saved = save_recordings([episodes[0]], target, overwrite=True)
    console.print(f"saved {episodes[0].name} as {target}")
    return saved[0].path


def _write_report(
    plan: DemoPlan,
    task_reports: dict[str, Path],
    watch: _Stopwatch,
    rrd: Path | None,
) -> Path:
    lines = [
        "# visclab demo report (simulated lab)",
        "",
        f"Total time {watch.elapsed_s() / 60:.1f} min "
        f"(budget {plan.budget_s / 60:.0f} min), on {_machine()}.",
        "",
        *_targets_section(_run_configs(plan)),
        "| stage | seconds |",
        "|---|---|",
        *[f"| {stage} | {seconds:.0f} |" for stage, seconds in watch.stages.items()],
        "",
    ]
    for name, report in task_reports.items():
        rel = report.relative_to(plan.run_root)
        lines += [f"## {name}", "", f"Full report: [{rel}]({rel})", ""]
        body = report.read_text().splitlines()
        lines += [_relink(line, rel.parent) for line in body if not line.startswith("# ")]
        lines.append("")
    if rrd is not None:
        lines += ["## Rerun", "", f"One episode saved as `{rrd}`: `rerun {rrd}`.", ""]
    out = plan.run_root / "report.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def _machine() -> str:
    import os

    import torch

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "CPU only"
    return f"{os.cpu_count()} CPU cores, {device}"


def _run_configs(plan: DemoPlan) -> dict[str, dict[str, Any]]:
    """Each task's run ``config.json`` (training outcome and evaluation), by task name."""
    return {
        task.name: json.loads((plan.run_dir(task) / "config.json").read_text())
        for task in plan.tasks
    }


def _targets_section(configs: dict[str, dict[str, Any]]) -> list[str]:
    """The issue's targets on the held-out simulated videos, measured, met or missed."""
    rows: list[tuple[str, str, str, bool]] = []
    for config in configs.values():
        evaluation = config.get("evaluation", {})
        if "classification" in evaluation:
            scores = evaluation["classification"]
            rows.append(("video-level accuracy", "100 %", f"{scores['video_accuracy']:.1%} "
                         f"of {scores['videos']} test videos", scores["video_accuracy"] >= 1.0))
            rows.append(("window-level accuracy", f"≥ {PAPER_WINDOW_ACCURACY:.1%}",
                         f"{scores['window_accuracy']:.1%} of {scores['windows']} windows",
                         scores["window_accuracy"] >= PAPER_WINDOW_ACCURACY))
        for scheme, result in evaluation.get("regression", {}).items():
            for level in result.get("levels", []):
                error = level["median_relative_error"]
                rows.append((
                    f"{scheme}: {level['sample']} ({level['label_cp']:.2f} cP)",
                    f"median rel. error ≤ {MEDIAN_RELATIVE_ERROR_TARGET:.0%}",
                    f"{error:.1%} ({level['videos']} video{'s' if level['videos'] != 1 else ''})",
                    error <= MEDIAN_RELATIVE_ERROR_TARGET,
                ))
    met = sum(row[3] for row in rows)
    lines = [
        "## Targets (held-out simulated videos)",
        "",
        f"{met} of {len(rows)} targets met.",
        "",
        "| target | wanted | measured | |",
        "|---|---|---|---|",
        *[f"| {name} | {wanted} | {got} | {'met' if ok else '**missed**'} |"
          for name, wanted, got, ok in rows],
        "",
    ]
    if met < len(rows):
        lines += [*_why_missed(configs), ""]
    return lines


def _why_missed(configs: dict[str, dict[str, Any]]) -> list[str]:
    """Name what the measurements say went wrong: confused classes, training seen."""
    reasons = []
    for task_name, config in configs.items():
        scores = config.get("evaluation", {}).get("classification")
        if scores:
            classes, confusion = scores["classes"], scores["confusion"]
            confused = [
                (classes[i], classes[j], count / sum(row))
                for i, row in enumerate(confusion)
                for j, count in enumerate(row)
                if i != j and sum(row) and count / sum(row) >= 0.1
            ]
            if confused:
                text = "; ".join(f"{a} taken for {b} in {share:.0%} of its windows"
                                 for a, b, share in confused)
                if {"mango_juice", "dish_soap"} <= {name for pair in confused for name in pair}:
                    text += (". In the simulated lab, calibrated against the paper's real "
                             "videos, mango juice and dish soap are both still after the push, "
                             "so their clips differ only in how the surface creeps back")
                reasons.append(f"- Classification errors: {text}.")
        windows_seen = config.get("autoencoder", {}).get("windows_seen")
        if windows_seen:
            reasons.append(
                f"- {task_name}: the autoencoder saw {windows_seen} windows in its budget "
                "(about 50 windows/s on 2 CPU cores); the paper trained 300 epochs over "
                "~16 000 windows on a GPU. A longer `--budget-min` or a GPU lets it see more."
            )
    return ["Why targets were missed, from the measurements:", "", *reasons]


def _relink(line: str, prefix: Path) -> str:
    """Point the task report's relative image links at their folder."""
    return line.replace("](plots/", f"]({prefix.as_posix()}/plots/")


def _print_summary(
    plan: DemoPlan,
    sessions: dict[str, Path],
    report: Path,
    rrd: Path | None,
    watch: _Stopwatch,
    console: Console,
) -> None:
    console.print(Rule("done"))
    console.print(f"finished in {watch.elapsed_s() / 60:.1f} min")
    console.print(f"report:   {report}")
    for task in plan.tasks:
        console.print(f"{task.name}: session {sessions[task.name]}, "
                      f"dataset {plan.dataset_dir(task)}, run {plan.run_dir(task)}")
    some_log = next(iter(sorted((sessions[plan.tasks[0].name] / "episodes").glob("*.mcap"))), None)
    console.print("\nnext steps:")
    if rrd is not None:
        console.print(f"  rerun {rrd}                      # open the saved episode in Rerun")
    if some_log is not None:
        console.print(f"  visclab view {some_log}   # one episode, straight from its log")
        console.print(f"  visclab info {some_log}")
    task = plan.tasks[0]
    console.print(
        f"  visclab build-dataset {sessions[task.name]} --out {plan.dataset_dir(task)}-v2"
        "   # rebuild the dataset"
    )
    console.print(
        f"  visclab train autoencoder {plan.dataset_dir(task)} --out runs/{task.name}-v2"
        "   # retrain"
    )
    console.print(f"  visclab evaluate {plan.run_dir(task)}")


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_command(
        fresh: Annotated[bool, typer.Option("--fresh", help="start over: remove what an "
                                            "earlier demo recorded, built and trained")] = False,
        full: Annotated[bool, typer.Option("--full", help="also train the frozen and "
                                           "unpretrained regression schemes")] = False,
        budget_min: Annotated[float, typer.Option("--budget-min", min=3.0,
                                                  help="time budget in minutes")] = 18.0,
        repetitions: Annotated[int | None, typer.Option("--repetitions", min=3,
                                                        help="repetitions per sample")] = None,
        root: Annotated[Path, typer.Option("--root", help="folder for sessions/, "
                                           "datasets/ and runs/")] = Path("."),
    ) -> None:
        """Run the whole chain on the simulated lab: record, build, train, evaluate, report."""
        plan = DemoPlan(root=root, budget_s=budget_min * 60, full=full, fresh=fresh)
        if repetitions is not None:
            plan.tasks = tuple(
                DemoTask(t.name, t.protocol_file, repetitions, t.share_of_training)
                for t in plan.tasks
            )
        run_demo(plan)

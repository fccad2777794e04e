"""The demo's stages on the public APIs: record, build, train, real videos, one ``.rrd``.

Every stage reuses what an earlier run left, so an interrupted demo continues.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from visclab.demo.plan import (
    DEMO_BATCH_SIZE,
    TEST_FRACTION,
    VAL_FRACTION,
    DemoPlan,
    DemoSizing,
    DemoTask,
)
from visclab.errors import VisclabError
from visclab.formats.session_record import SessionManifest
from visclab.processing.options import BuildOptions
from visclab.processing.runner import expand_inputs
from visclab.stock_protocols import stock_protocol

if TYPE_CHECKING:
    from visclab.collection.session_runner import RoundDeadline
    from visclab.formats.range_verdict import RangeVerdict

# The classification task spends its time on the autoencoder (its head is a quick
# logistic regression); the regression task shares its time between the autoencoder,
# whose encoder the clip head reads (the targets), and fine-tuning the encoder with the
# paper's head (the unfrozen scheme, the paper's best, a reference row), which gets the
# smaller part: the clip head gains most from the autoencoder's first minute.
AUTOENCODER_SHARE = {"classification": 0.9, "regression": 0.75}
WINDOWS_PER_VIDEO = 24
# The regressor's learning rate, chosen on the validation videos of a demo run
# (benchmarks/README.md, "The regressor's learning rate").
HEAD_LR = 1e-4
VAL_MAX_WINDOWS = 480


class DemoError(VisclabError):
    """The demo cannot go on (a stage failed); the message names the stage and what to do."""


def protocol_path(name: str) -> Path:
    """A stock protocol shipped with visclab (package data)."""
    return stock_protocol(name)


def remove_outputs(plan: DemoPlan, console: Console) -> None:
    for path in (
        *(plan.sessions_dir / plan.session_id(task) for task in plan.tasks),
        *(plan.dataset_dir(task) for task in plan.tasks),
        plan.real_dataset_dir,
        plan.run_root,
    ):
        if path.exists():
            console.print(f"--fresh: removing {path}", highlight=False)
            shutil.rmtree(path)


def record(
    plan: DemoPlan,
    task: DemoTask,
    repetitions: int,
    console: Console,
    deadline: RoundDeadline | None = None,
) -> Path:
    """Record (or continue) the task's session; with ``deadline`` it may stop between
    repetition rounds, the rest left planned."""
    # Lazy: `visclab --help` must not load protobuf.
    from visclab.collection import SessionOptions, record_session

    session_id = plan.session_id(task)
    session_dir = plan.sessions_dir / session_id
    resume = session_id if (session_dir / "session.json").exists() else None
    if resume:
        counts = SessionManifest.load(session_dir).counts()
        if counts["recorded"] > 0 and counts["recorded"] == sum(counts.values()):
            console.print(f"reusing the recorded session {session_dir}", highlight=False)
            return session_dir
    result = record_session(
        protocol_path(task.protocol_file),
        SessionOptions(
            robot="sim",
            camera="sim",
            out=plan.sessions_dir,
            repetitions=repetitions,
            resume=resume,
            fast=True,
            yes=True,
            resolution=plan.resolution,
            console=console,
            session_id=None if resume else session_id,
            deadline=deadline,
        ),
    )
    if result.stopped_by_deadline and not result.failed:
        console.print(f"{recording_note(task, result.session_dir)}", highlight=False)
        return result.session_dir
    if not result.complete:
        raise DemoError(
            f"the {task.name} session {result.session_dir} has unrecorded episodes "
            f"({', '.join(result.failed) or 'see session.json'}); run `visclab demo` again "
            "to retry them, or `visclab demo --fresh` to start over"
        )
    return result.session_dir


def recording_note(task: DemoTask, session_dir: Path) -> str | None:
    """What the report says of a session left with planned episodes (the recording
    stopped at the data stages' time budget); None when every episode was recorded."""
    counts = SessionManifest.load(session_dir).counts()
    total = sum(counts.values())
    if counts["recorded"] == total:
        return None
    return (
        f"{task.name}: the recording stopped between repetitions at the data stages' time "
        "limit (the machine ran slower than the probe measured, or too slow for the planned "
        f"repetitions inside the budget's allowance), with {counts['recorded']} of {total} "
        "planned episodes"
    )


def build(plan: DemoPlan, task: DemoTask, session_dir: Path, console: Console) -> None:
    # Lazy: `visclab --help` must not load cv2.
    from visclab.processing import DatasetStore, build_dataset

    out = plan.dataset_dir(task)
    if (out / "manifest.json").exists():
        store = DatasetStore.open(out)
        console.print(f"reusing the dataset {out} ({len(store.videos)} videos)", highlight=False)
        return
    store = build_dataset(
        [session_dir],
        out,
        options=BuildOptions(
            workers=plan.workers, test_fraction=TEST_FRACTION, val_fraction=VAL_FRACTION, seed=0
        ),
    )
    counts = " / ".join(f"{len(store.indices(s))} {s}" for s in ("train", "val", "test"))
    console.print(f"built {out}: {len(store.videos)} videos ({counts})", highlight=False)


def training_config(plan: DemoPlan, sizing: DemoSizing, **overrides: Any):
    """The demo's CPU-sized training: small batches at a higher rate, a fresh draw of a few
    windows per video each epoch, the precision and threads the probe found fastest,
    stopped by the time budget or by the validation loss."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models import TrainConfig

    base: dict[str, Any] = {
        "epochs": 1000,
        "batch_size": DEMO_BATCH_SIZE,
        "lr": 1e-3,
        "windows_per_video": WINDOWS_PER_VIDEO,
        "val_max_windows": VAL_MAX_WINDOWS,
        "amp": sizing.bf16,
        "channels_last": sizing.channels_last,
        "num_threads": sizing.threads if plan.device != "cuda" else None,
        "device": plan.device,
        "seed": 0,
    }
    return TrainConfig(**{**base, **overrides})


def train(
    plan: DemoPlan, task: DemoTask, sizing: DemoSizing, budget_s: float, console: Console
) -> None:
    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models import train_autoencoder, train_classifier, train_regressor
    from visclab.models.architecture import named_architecture
    from visclab.models.clip_head_training import train_clip_head

    run = plan.run_dir(task)
    schemes = ["unfrozen", "frozen", "unpretrained"] if plan.full else ["unfrozen"]
    ae_share = AUTOENCODER_SHARE[task.name]
    if task.name == "regression" and plan.full:
        ae_share = 0.3
    if (run / "autoencoder.safetensors").exists() and _autoencoder_finished(run):
        console.print(f"reusing the trained autoencoder in {run}", highlight=False)
    else:
        train_autoencoder(
            plan.dataset_dir(task),
            run,
            training_config(plan, sizing, time_budget_s=budget_s * ae_share, patience_epochs=25),
            arch=named_architecture(plan.arch),
            resume=(run / "config.json").exists(),
            console=console,
        )
    if task.name == "classification":
        train_classifier(run, window_stride=2, device=plan.device)
        train_clip_head(run, device=plan.device)
        return
    head_budget_s = budget_s * (1 - ae_share) / len(schemes)
    for scheme in schemes:
        if (run / f"regressor-{scheme}.safetensors").exists():
            console.print(f"reusing the {scheme} regressor in {run}", highlight=False)
            continue
        head_config = training_config(
            plan, sizing, lr=HEAD_LR, time_budget_s=head_budget_s, augment=False, patience_epochs=25
        )
        train_regressor(run, scheme, head_config, target="log_cp", force=True, console=console)
    train_clip_head(run, device=plan.device)


def _autoencoder_finished(run: Path) -> bool:
    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.run import Run

    return bool(Run.open(run).record.autoencoder.stopped_by)


@dataclass(frozen=True)
class RealVideoResult:
    """What the sim-trained runs say about one real mask video. ``label_cp`` is the
    fluid's catalogue viscosity; the ``*_cp`` estimates come from the regression run
    (trained on glycerol only, so for these fluids only their order means anything)."""

    video: str
    fluid_class: str
    predicted: str
    vote_share: float
    clip_head_predicted: str | None = None
    label_cp: float | None = None
    clip_head_cp: float | None = None
    regressor_cp: float | None = None
    class_range: RangeVerdict | None = None
    """The training-range verdict of the classification run's answer (its clip head's
    where it made the call); None: not measured."""
    value_range: RangeVerdict | None = None
    """The same for the regression run's answer (:attr:`estimated_cp`)."""

    @property
    def named_right(self) -> bool:
        """The demo's answer for the video: the clip head's where the run has one."""
        return (self.clip_head_predicted or self.predicted) == self.fluid_class

    @property
    def estimated_cp(self) -> float | None:
        """The regression run's answer: its clip head's where it has one."""
        return self.clip_head_cp if self.clip_head_cp is not None else self.regressor_cp


def holds_mask_videos(folder: Path) -> bool:
    """``folder`` holds at least one video the mask importer takes (its own listing)."""
    # Lazy: `visclab --help` must not load cv2.
    from visclab.processing.mask_videos import MASK_PATTERNS

    return folder.is_dir() and bool(expand_inputs([folder], MASK_PATTERNS))


def check_real_masks(folder: Path) -> Path:
    """``folder`` when :func:`holds_mask_videos`, so a wrong ``--real-masks`` fails
    before the budget is spent, not at stage 5.

    Raises:
        DemoError: not a folder, or no mask video in it.
    """
    # Lazy: `visclab --help` must not load cv2.
    from visclab.processing.mask_videos import MASK_PATTERNS

    if not folder.is_dir():
        raise DemoError(f"--real-masks {folder} is not a folder of mask videos")
    if not holds_mask_videos(folder):
        raise DemoError(
            f"--real-masks {folder} holds no mask videos ({', '.join(MASK_PATTERNS)}): give "
            "the folder of the real mask videos, or leave --real-masks out"
        )
    return folder


def real_videos(plan: DemoPlan, console: Console) -> list[RealVideoResult] | None:
    """The sim-trained classifier (and regressor, when the plan has one) on the real mask
    videos, imported at the simulated dataset's physical scale (same crop in cm, 40 × 100
    pixels); None without videos."""
    # Lazy: `visclab --help` must not load cv2 or safetensors etc.
    from visclab.models.prediction import predict_clip
    from visclab.processing import DatasetStore, import_masks

    if plan.real_masks is None:
        return None
    tasks = {task.name: task for task in plan.tasks}
    classification = tasks["classification"]
    regression = tasks.get("regression")
    out = plan.real_dataset_dir
    if (out / "manifest.json").exists():
        store = DatasetStore.open(out)
    else:
        sim_config = DatasetStore.open(plan.dataset_dir(classification)).config
        store = import_masks(
            [plan.real_masks],
            out,
            "paper",
            sim_config.for_another_camera(),
            options=BuildOptions(test_fraction=0.0, val_fraction=0.0),
        )
    results = []
    for index, video in enumerate(store.videos):
        frames = store.video_frames(index)
        motion = video.surface_motion_percent
        named = predict_clip(
            plan.run_dir(classification),
            frames,
            source=video.id,
            device=plan.device,
            surface_motion_percent=motion,
        )
        valued = (
            predict_clip(
                plan.run_dir(regression),
                frames,
                source=video.id,
                device=plan.device,
                surface_motion_percent=motion,
            )
            if regression is not None
            else None
        )
        results.append(
            RealVideoResult(
                class_range=_answer_range(named),
                value_range=_answer_range(valued) if valued else None,
                video=video.id,
                fluid_class=video.fluid_class,
                predicted=named.fluid_class or "",
                vote_share=float(named.class_vote_share or 0.0),
                clip_head_predicted=named.clip_head_fluid_class,
                label_cp=video.viscosity_cp,
                clip_head_cp=valued.clip_head_viscosity_cp if valued else None,
                regressor_cp=valued.viscosity_cp if valued else None,
            )
        )
    right = sum(r.named_right for r in results)
    outside = sum(r.class_range is not None and r.class_range.in_range is False for r in results)
    console.print(
        f"real mask videos: {right} of {len(results)} fluids named right, {outside} marked "
        "out of the training range",
        highlight=False,
    )
    return results


def _answer_range(prediction) -> RangeVerdict | None:
    """The verdict of a prediction's answer: its clip head's where it made the call."""
    made_call = (
        prediction.clip_head_fluid_class is not None
        or prediction.clip_head_viscosity_cp is not None
    )
    return prediction.clip_head_range if made_call else prediction.window_range


def save_rrd(plan: DemoPlan, session_dir: Path, console: Console) -> Path | None:
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.view.recordings import save_recordings

    episodes = sorted((session_dir / "episodes").glob("*.mcap"))
    if not episodes:
        return None
    target = plan.run_root / "episode.rrd"
    saved = save_recordings([episodes[0]], target, overwrite=True)
    console.print(f"saved {episodes[0].name} as {target}", highlight=False)
    return saved[0].path

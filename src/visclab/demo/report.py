"""The demo's ``report.md``: targets measured on held-out simulated test videos, the plan
the probe chose, the model, which split chose what, stage times, the real videos, and
each task's evaluation report."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from scipy.stats import spearmanr

from visclab.atomic_file import write_text_atomic
from visclab.demo.plan import DemoPlan, DemoSizing, repetitions_text
from visclab.demo.probe import SLOW_SETTING_FACTOR, MachineProbe, TrainingSpeed
from visclab.demo.separability import (
    EarlyClassReference,
    EarlyRankReference,
    TaskSeparability,
    WindowReference,
    measure_separability,
)
from visclab.demo.stages import RealVideoResult
from visclab.formats.range_verdict import answer_cell
from visclab.models.architecture import (
    ARCHITECTURES,
    ArchitectureConfig,
    Autoencoder,
    multiply_accumulates,
)
from visclab.models.clip_head import choice_text
from visclab.processing import DatasetStore
from visclab.sim.class_overlap import OVERLAP_ZONES, SEPARABLE_D_PRIME, zone_of

if TYPE_CHECKING:
    from visclab.formats.run_config import ClipHeadFigures
    from visclab.models.run import RunConfig

PAPER_WINDOW_ACCURACY = 0.971
MEDIAN_RELATIVE_ERROR_TARGET = 0.10
SPEARMAN_TARGET = 0.95
WALL_TIME_TARGET_S = 20 * 60
WINDOW_REACH_SOURCE = 'docs/models.md, "How far a window head reaches"'
"""Where the measurement of a window head's reach in the simulated lab is written down,
with its date: it was taken apart from any demo run, so the report cites it, never quotes it."""


@dataclass(frozen=True)
class Target:
    name: str
    wanted: str
    measured: str
    met: bool
    stretch: bool = False
    counted: bool = True  # False: a reference row, shown beside the counted one


def targets(
    configs: dict[str, RunConfig],
    real: list[RealVideoResult] | None,
    elapsed_s: float,
) -> list[Target]:
    """Every target of the demo, measured from the runs' stored evaluations.

    Where a run has a clip head, its per-video figures are the ones counted for the video
    and per-level targets; the paper's heads (majority vote of windows, the window
    regressor's video mean) are listed beside them as references, not counted twice.
    """
    rows: list[Target] = []
    for config in configs.values():
        rows += _run_targets(config)
    rows.append(
        Target(
            "wall time",
            f"≤ {WALL_TIME_TARGET_S / 60:.0f} min",
            f"{elapsed_s / 60:.1f} min",
            elapsed_s <= WALL_TIME_TARGET_S,
        )
    )
    if real is not None:
        rows += _real_targets(real)
    return rows


def _run_targets(config: RunConfig) -> list[Target]:
    """One run's targets from its stored evaluation: the clip head's counted where it has
    one, the paper's heads beside them as references."""
    rows: list[Target] = []
    evaluation = config.evaluation
    clip = evaluation.clip_head if evaluation else None
    scores = evaluation.classification if evaluation else None
    if clip is not None and clip.task == "classification" and clip.video_accuracy is not None:
        rows.append(
            Target(
                "video-level accuracy (clip head)",
                "100 %",
                f"{clip.video_accuracy:.1%} of {clip.videos} test videos "
                f"({_per_class(clip.videos_per_class)})",
                clip.video_accuracy >= 1.0,
            )
        )
    if scores:
        rows.append(
            Target(
                "video-level accuracy (paper: majority vote of windows)"
                if clip is not None
                else "video-level accuracy",
                "100 %",
                f"{scores.video_accuracy:.1%} of {scores.videos} test videos "
                f"({_per_class(scores.videos_per_class)})",
                scores.video_accuracy >= 1.0,
                counted=clip is None,
            )
        )
        rows.append(
            Target(
                "window-level accuracy",
                f"≥ {PAPER_WINDOW_ACCURACY:.1%}",
                f"{scores.window_accuracy:.1%} of {scores.windows} windows",
                scores.window_accuracy >= PAPER_WINDOW_ACCURACY,
            )
        )
    if clip is not None and clip.task == "regression":
        rows += _regression_targets("clip head", clip.levels, clip.spearman_rho, clip.videos)
    regression = (evaluation.regression if evaluation else None) or {}
    for scheme, result in regression.items():
        rows += _regression_targets(
            f"{scheme} (paper's head)" if clip is not None else scheme,
            result.levels,
            result.spearman_rho,
            result.videos,
            counted=clip is None,
        )
    return rows


def _real_targets(real: list[RealVideoResult]) -> list[Target]:
    """The stretch rows on the real videos: named right, marked out of range, in order."""
    right = sum(r.named_right for r in real)
    wrong = [r for r in real if not r.named_right]
    marked = sum(r.class_range is not None and r.class_range.in_range is False for r in wrong)
    rows = [
        Target(
            "stretch: real mask videos named right",
            f"{len(real)} of {len(real)}",
            f"{right} of {len(real)}",
            right == len(real),
            stretch=True,
        ),
        Target(
            "stretch: real mask videos named wrong, marked out of the training range",
            "every one",
            f"{marked} of {len(wrong)}",
            marked == len(wrong),
            stretch=True,
        ),
    ]
    rho, ranked = real_rank_rho(real)
    if rho is not None:
        rows.append(
            Target(
                "real mask videos in order of viscosity (regression clip head, trained "
                "on glycerol only; Spearman ρ against the catalogue)",
                f"≥ {SPEARMAN_TARGET}",
                f"{rho:.3f} over {ranked} videos",
                rho >= SPEARMAN_TARGET,
                counted=False,
            )
        )
    return rows


def real_rank_rho(real: list[RealVideoResult]) -> tuple[float | None, int]:
    """(Spearman ρ of the regression run's estimates against the catalogue viscosities,
    videos ranked) over the real videos that have both; ρ None below two distinct
    viscosities or for constant estimates."""
    pairs = [
        (r.label_cp, r.estimated_cp)
        for r in real
        if r.label_cp is not None and r.estimated_cp is not None
    ]
    truth = {label for label, _ in pairs}
    estimates = {estimate for _, estimate in pairs}
    if len(truth) < 2 or len(estimates) < 2:
        return None, len(pairs)
    return float(spearmanr(*zip(*pairs, strict=True)).statistic), len(pairs)


def _regression_targets(
    name: str, levels, rho: float | None, videos: int | None, *, counted: bool = True
) -> list[Target]:
    rows = []
    for level in levels:
        error, count = level.median_relative_error, level.videos
        rows.append(
            Target(
                f"{name}: {level.sample} ({level.label_cp:.2f} cP)",
                f"median rel. error ≤ {MEDIAN_RELATIVE_ERROR_TARGET:.0%}",
                f"{error:.1%} ({count} video{'s' if count != 1 else ''})",
                error <= MEDIAN_RELATIVE_ERROR_TARGET,
                counted=counted,
            )
        )
    if rho is not None:
        rows.append(
            Target(
                f"{name}: rank order (Spearman ρ)",
                f"≥ {SPEARMAN_TARGET}",
                f"{rho:.3f} over {videos} test videos",
                rho >= SPEARMAN_TARGET,
                counted=counted,
            )
        )
    return rows


def _per_class(counts: dict[str, int]) -> str:
    if not counts:
        return ""
    return ", ".join(f"{n} {name}" for name, n in counts.items())


def write_report(
    plan: DemoPlan,
    probe: MachineProbe,
    sizing: DemoSizing,
    configs: dict[str, RunConfig],
    task_reports: dict[str, Path],
    stages: dict[str, float],
    elapsed_s: float,
    real: list[RealVideoResult] | None,
    rrd: Path | None,
    *,
    recording_notes: list[str] | None = None,
) -> Path:
    rows = targets(configs, real, elapsed_s)
    separability, window_motion_accuracy = _separability_section(
        [
            measure_separability(task.name, DatasetStore.open(plan.dataset_dir(task)))
            for task in plan.tasks
        ]
    )
    main = [r for r in rows if not r.stretch and r.counted]
    met = sum(r.met for r in main)
    lines = [
        "# visclab demo report (simulated lab)",
        "",
        f"Total time {elapsed_s / 60:.1f} min (budget {plan.budget_s / 60:.0f} min"
        + (
            f", counted from the wrapper's start: {plan.spent_before_s:.0f} s of it came before "
            "the demo began"
            if plan.spent_before_s
            else ""
        )
        + f"), on {_machine(probe)}.",
        "",
        "## Targets (held-out simulated test videos)",
        "",
        f"{met} of {len(main)} targets met"
        + "".join(f"; stretch: {'met' if r.met else 'missed'}" for r in rows if r.stretch)
        + ".",
        "",
        "| target | wanted | measured | |",
        "|---|---|---|---|",
        *[f"| {r.name} | {r.wanted} | {r.measured} | {_verdict(r)} |" for r in rows],
        "",
        *_misses(configs, window_motion_accuracy),
        *_plan_section(plan, probe, sizing, configs, recording_notes or []),
        *_model_section(plan, configs),
        *_selection_section(configs),
        "## Stage times",
        "",
        "| stage | seconds |",
        "|---|---|",
        *[f"| {stage} | {seconds:.0f} |" for stage, seconds in stages.items()],
        "",
        *_real_section(plan, real),
        *separability,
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
    write_text_atomic(out, "\n".join(lines) + "\n")
    return out


def _verdict(row: Target) -> str:
    if not row.counted:
        return f"reference ({'met' if row.met else 'missed'})"
    return "met" if row.met else "**missed**"


def _misses(configs: dict[str, RunConfig], window_motion_accuracy: float | None) -> list[str]:
    """What the measurements say about the misses: which classes were confused, whether
    the window head errs by window or by video (and what one window's own motion tells,
    ``window_motion_accuracy``), which levels were predicted too high or too low."""
    lines: list[str] = []
    for config in configs.values():
        evaluation = config.evaluation
        if evaluation is None:
            continue
        if evaluation.clip_head is not None:
            lines += _overlap_lines(evaluation.clip_head)
        scores = evaluation.classification
        extra = (scores.model_extra or {}) if scores is not None else {}
        classes, confusion = extra.get("classes"), extra.get("confusion")
        if classes and confusion:
            confused = [
                f"{classes[i]} taken for {classes[j]} in {count / sum(row):.0%} of its windows"
                for i, row in enumerate(confusion)
                for j, count in enumerate(row)
                if i != j and sum(row) and count / sum(row) >= 0.05
            ]
            if confused:
                lines.append(f"- classification: {'; '.join(confused)}")
        in_wrong, wrong = extra.get("missed_windows_in_wrong_videos"), extra.get("wrong_videos")
        if scores is not None and in_wrong is not None and wrong is not None and scores.windows:
            missed = round((1 - scores.window_accuracy) * scores.windows)
            if missed and scores.window_accuracy < PAPER_WINDOW_ACCURACY:
                motion = (
                    ""
                    if window_motion_accuracy is None
                    else f" One window's own surface motion names {window_motion_accuracy:.0%} "
                    "of the validation windows (the per-window reference below)."
                )
                lines.append(
                    f"- window-level accuracy: {in_wrong} of the {missed} missed test windows "
                    f"lie in the {wrong} test video{'s' if wrong != 1 else ''} whose majority "
                    f"vote is wrong: the window head errs video by video.{motion} "
                    f"Whether a head that reads one window can reach "
                    f"{PAPER_WINDOW_ACCURACY:.1%} in the simulated lab was measured apart "
                    f"from this run, on another day, with a longer-trained encoder "
                    f"({WINDOW_REACH_SOURCE}); the target stays in the table."
                )
        for scheme, result in (evaluation.regression or {}).items():
            off = [
                f"{level.sample} {(level.model_extra or {}).get('mean_cp', float('nan')):.2f} "
                f"cP for {level.label_cp:.2f}"
                for level in result.levels
                if level.median_relative_error > MEDIAN_RELATIVE_ERROR_TARGET
            ]
            if off:
                lines.append(
                    f"- regression ({scheme}), mean prediction per level: {'; '.join(off)}"
                )
    return ["Where the misses are, from the test videos:", "", *lines, ""] if lines else []


def _overlap_lines(clip: ClipHeadFigures) -> list[str]:
    """Which test videos were drawn where their class's range meets another's in the
    simulated lab (:mod:`visclab.sim.class_overlap`), and whether the clip head's misses
    lie there."""
    if clip.task != "classification" or not clip.outcomes:
        return []
    zoned = [(o, zone_of(o.fluid_class, o.viscosity_cp)) for o in clip.outcomes]
    inside = sum(zone is not None for _, zone in zoned)
    wrong = [
        (o, zone is not None and zone.explains(o.fluid_class, o.viscosity_cp, o.predicted))
        for o, zone in zoned
        if o.predicted != o.fluid_class
    ]
    zones = "; ".join(z.text() for z in OVERLAP_ZONES)
    line = (
        f"- classification clip head: {inside} of {len(zoned)} test videos were drawn where "
        f"their class's viscosity range meets another's, measured in the simulated lab as a "
        f"separation d′ < {SEPARABLE_D_PRIME:g} of the surface motion (`visclab sim "
        f"calibrate`, docs/sim.md): {zones}."
    )
    if wrong:
        missed = ", ".join(
            f"{o.fluid_class} at {o.viscosity_cp:.3g} cP taken for {o.predicted} "
            f"({'in its zone' if explained else '**not** a zone confusion'})"
            for o, explained in wrong
        )
        outside = sum(not explained for _, explained in wrong)
        line += f" Wrong: {missed}." + (
            " Every miss lies where the two fluids move alike: out of the simulated lab's "
            "physical reach for these draws; the target stays in the table."
            if not outside
            else f" {outside} of the {len(wrong)} misses are not a zone's confusion: the model's."
        )
    return [line]


def _machine(probe: MachineProbe) -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{probe.cpu_count} CPU cores, device {probe.device}, load average {load:.2f} at the end"


def _setting(speed: TrainingSpeed) -> str:
    threads = f"{speed.threads} thread{'s' if speed.threads != 1 else ''}"
    precision = "bf16" if speed.bf16 else "fp32"
    return f"{threads} {precision}{' channels_last_3d' if speed.channels_last else ''}"


def _plan_section(
    plan: DemoPlan,
    probe: MachineProbe,
    sizing: DemoSizing,
    configs: dict[str, RunConfig],
    recording_notes: list[str],
) -> list[str]:
    speeds = ", ".join(
        f"{_setting(s)}: {'≥ ' if s.first_step_only else ''}{s.windows_per_s:.0f}"
        for s in probe.training
    )
    best = probe.best
    lines = [
        "## Plan (sized by a probe of this machine, as loaded as it was)",
        "",
        f"- probe ({probe.probe_s:.0f} s): training windows/s — {speeds}; chosen {_setting(best)}"
        + (
            " (0: ruled out; a setting whose steps gave a non-finite loss rules out bf16 whole)"
            if any(s.windows_per_s == 0.0 for s in probe.training)
            else ""
        )
        + (
            f" (≥: its first step only, over {SLOW_SETTING_FACTOR:g} × slower than the fastest "
            "so far; a bf16 setting given up so ends the bf16 trials)"
            if any(s.first_step_only for s in probe.training)
            else ""
        ),
        f"- one episode recorded and built: {sizing.episode_s:.2f} s estimated "
        f"(measured on real episodes: {probe.record_episode_s:.2f} s to record one, "
        f"{probe.build_episode_s:.2f} s to rebuild it in one process, the rebuild's share × "
        f"{probe.parallel_slowdown:.2f} for {plan.workers} processes at once on this machine "
        "as loaded)",
        f"- {repetitions_text(sizing.repetitions)} per sample at {plan.resolution[0]} × "
        f"{plan.resolution[1]} ({sizing.why}); recording and building estimated at "
        f"{sizing.data_s:.0f} s",
        *(f"- {note}" for note in recording_notes),
        f"- training guaranteed {sizing.training_s:.0f} s, shared between the tasks; "
        f"{sizing.reserve_s:.0f} s kept after it for the heads, the evaluation, the real "
        "videos and the .rrd (their measured cost scaled to this machine's fp32 training rate)",
    ]
    for task, config in configs.items():
        ae = config.autoencoder
        fell_back = (
            " in fp32: bf16 gave non-finite values on this machine, so the training went on "
            "in fp32 (the skipped steps left the weights as they were)"
            if best.bf16 and not ae.training.amp
            else ""
        )
        lines.append(
            f"- {task}: the autoencoder saw {ae.windows_seen} windows in "
            f"{ae.epochs_done} epochs ({ae.train_s} s, stopped by "
            f"{ae.stopped_by}); best epoch {ae.best_epoch}{fell_back}"
        )
        for scheme, record in config.regressors.items():
            lines.append(
                f"- {task}: {scheme} regressor (target {record.target}) saw "
                f"{record.windows_seen} windows in {record.epochs_done} epochs "
                f"(stopped by {record.stopped_by}); best epoch {record.best_epoch}"
            )
    return [*lines, ""]


def _model_section(plan: DemoPlan, configs: dict[str, RunConfig]) -> list[str]:
    def describe(arch: ArchitectureConfig) -> tuple[int, dict[str, int]]:
        return sum(p.numel() for p in Autoencoder(arch).parameters()), multiply_accumulates(arch)

    first = next(iter(configs.values()))
    used = ArchitectureConfig.from_dict(first.architecture.model_dump())
    paper = ARCHITECTURES["paper"]
    used_params, used_macs = describe(used)
    paper_params, paper_macs = describe(paper)
    lines = [
        "## Model",
        "",
        "| architecture | conv channels | FC | latent | parameters | MACs per window "
        "(encoder) | MACs per window (autoencoder) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, arch, params, macs in (
        (f"{plan.arch} (used)", used, used_params, used_macs),
        ("paper", paper, paper_params, paper_macs),
    ):
        lines.append(
            f"| {name} | {'/'.join(map(str, arch.channels))} | "
            f"{'/'.join(map(str, arch.fc_hidden))} | {arch.latent_dim} | {params / 1e6:.2f} M | "
            f"{macs['encoder'] / 1e6:.0f} M | {macs['autoencoder'] / 1e6:.0f} M |"
        )
    share = used_macs["autoencoder"] / paper_macs["autoencoder"]
    if plan.arch != "paper":
        lines += [
            "",
            f"The demo uses `{plan.arch}`: the paper's layers, kernels and pools (the same "
            f"feature grid) with fewer channels, {share:.0%} "
            "of the paper's multiply-accumulates, so that on 2 CPU cores it sees about three "
            "times the windows in the same time (`benchmarks/bench_train.py`). "
            "`visclab train` defaults to `paper`.",
        ]
    return [*lines, ""]


def _selection_section(configs: dict[str, RunConfig]) -> list[str]:
    lines = ["## Splits and model selection", ""]
    for task, config in configs.items():
        dataset = config.dataset
        lines.append(
            f"- {task}: {dataset.videos} videos split by video into "
            f"{dataset.train_videos} train / {dataset.val_videos} validation / "
            f"{dataset.test_videos} test, stratified by "
            f"{'fluid' if task == 'classification' else 'glycerol level'}"
        )
    clips = [
        f"{task} {choice_text(config.clip_head)}"
        for task, config in configs.items()
        if config.clip_head
    ]
    lines += [
        "- the validation videos chose the autoencoders' and regressors' best epochs, "
        "stopped them early, and chose the classifier's regularisation"
        + (
            f"; cross-validation over the train and validation videos chose the clip heads' "
            f"settings ({'; '.join(clips)}), which were then fitted on all of those videos"
            if clips
            else ""
        )
        + "; the test videos were read once, by the final evaluation",
        "",
    ]
    return lines


def _real_section(plan: DemoPlan, real: list[RealVideoResult] | None) -> list[str]:
    lines = ["## Sim to real: the sim-trained models on real mask videos", ""]
    if real is None:
        return [
            *lines,
            "No real videos were given (`visclab demo --real-masks DIR`; the paper's five "
            "mask videos are used from `../shared/data/vid2visc-masks/` when present).",
            "",
        ]
    lines += [
        f"From `{plan.real_masks}`, imported with the simulated dataset's processing at the "
        "same physical scale (22 cm crop, 40 × 100 px; the scale from the real bottle's "
        "fluid span). Never used for training or selection.",
        "",
        "| video | fluid | clip head | paper's vote | share of windows | in range "
        "| catalogue cP | regression clip head cP | paper's regressor cP | in range |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *[
            f"| {r.video} | {r.fluid_class} | {_shown(r.clip_head_predicted, r.class_range)} "
            f"| {_shown(r.predicted, r.class_range)} | {r.vote_share:.0%} "
            f"| {_range_cell(r.class_range)} | {_cp(r.label_cp)} "
            f"| {_shown(_cp(r.clip_head_cp), r.value_range)} "
            f"| {_shown(_cp(r.regressor_cp), r.value_range)} | {_range_cell(r.value_range)} |"
            for r in real
        ],
        "",
        "*In range*: whether the video's features lie in the run's training range (its "
        "answer's head: the clip head where it made the call): the Mahalanobis distance "
        "from the simulated train videos' features against the 99th percentile of the "
        "simulated validation videos' (`visclab.models.feature_range`). An answer out of "
        "range, shown in parentheses, is no sound answer.",
        "",
        *_out_of_range_lines(real),
    ]
    rho, ranked = real_rank_rho(real)
    if rho is not None:
        lines += [
            "The regression run was trained on glycerol solutions (1–224 cP) only, so its "
            "values for these fluids are not measurements; their order is the check: "
            f"Spearman ρ {rho:.3f} against the catalogue viscosities over {ranked} videos.",
            "",
        ]
    return lines


def _range_cell(verdict) -> str:
    """A real video's verdict (a :class:`RangeVerdict` or None) as a table cell."""
    if verdict is None:
        return "—"
    if verdict.in_range is None:
        return verdict.column
    sign = "≤" if verdict.in_range else ">"
    word = "yes" if verdict.in_range else "**no**"
    return f"{word} ({verdict.distance:.3g} {sign} {verdict.threshold:.3g})"


def _shown(answer: str | None, verdict) -> str:
    """A run's answer for a real video, in parentheses when out of its training range."""
    if answer is None or answer == "—":
        return "—"
    return answer_cell(answer, None if verdict is None else verdict.column)


def _out_of_range_lines(real: list[RealVideoResult]) -> list[str]:
    """How many real videos each run marks out of its training range."""
    parts = []
    for name, verdicts in (
        ("classification", [r.class_range for r in real]),
        ("regression", [r.value_range for r in real]),
    ):
        known = [v for v in verdicts if v is not None and v.in_range is not None]
        if known:
            outside = sum(v.in_range is False for v in known)
            parts.append(f"the {name} run {outside} of {len(known)}")
    if not parts:
        return []
    return [f"Marked out of the training range: {'; '.join(parts)}.", ""]


def _cp(value: float | None) -> str:
    return "—" if value is None else f"{value:.3g}"


def _separability_section(
    separability: list[TaskSeparability],
) -> tuple[list[str], float | None]:
    """How far apart the simulated samples are in the motion the masks show, from the
    stored 40 × 100 frames of every video (train, validation and test alike); and what one
    window's own motion names (None: no classification task)."""
    lines = [
        "## How far apart the simulated samples are",
        "",
        "Surface asymmetry (std of right-half minus left-half surface height, % of the "
        "strip's length) of every video's stored 40 × 100 frames, mean ± std over the "
        "videos of a sample; early = clip frames 0–49 (right after the push), late = "
        "100–149. Ranges that overlap mean the masks barely differ in that motion.",
        "",
    ]
    window_motion_accuracy: float | None = None
    for task in separability:
        lines += [
            f"| {task.task} sample | videos | cP | early | late |",
            "|---|---|---|---|---|",
            *(
                f"| {m.sample} | {m.videos} | {m.cp_min:.3g}–{m.cp_max:.3g} | "
                f"{m.early_mean:.2f} ± {m.early_std:.2f} | {m.late_mean:.2f} ± {m.late_std:.2f} |"
                for m in task.samples
            ),
            "",
            early_reference_text(task.early),
            "",
        ]
        if task.window is not None:
            lines += [window_reference_text(task.window), ""]
            window_motion_accuracy = task.window.accuracy
    return lines, window_motion_accuracy


def window_reference_text(reference: WindowReference) -> str:
    return (
        "One-number reference per window (not a model the demo uses): the surface "
        f"asymmetry within one {reference.window}-frame window, nearest class mean at its "
        f"window start over the {reference.train_videos} train videos, names "
        f"{reference.accuracy:.1%} of {reference.total} validation windows (chance "
        f"{1 / reference.classes:.0%})."
    )


def early_reference_text(reference: EarlyClassReference | EarlyRankReference) -> str:
    if isinstance(reference, EarlyClassReference):
        return (
            f"One-number reference (not a model the demo uses): the early asymmetry alone, "
            f"nearest class mean of the {reference.train_videos} train videos, names "
            f"{reference.right} of {reference.val_videos} validation videos."
        )
    rho = "—" if reference.rho is None else f"{reference.rho:.3f}"
    return (
        "One-number reference (not a model the demo uses): Spearman ρ of the early "
        f"asymmetry with viscosity over the {reference.videos} train and validation videos: "
        f"{rho} (more viscous, stiller)."
    )


def _relink(line: str, prefix: Path) -> str:
    """Point the task report's relative image links at their folder."""
    return line.replace("](plots/", f"]({prefix.as_posix()}/plots/")

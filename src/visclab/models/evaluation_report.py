"""``report.md`` rendered from one evaluation's results (:mod:`evaluation_results`): the
markdown only, every figure computed before."""

from __future__ import annotations

from visclab.models.clip_head import (
    MEDIAN_NUDGE_LOG10,
    choice_text,
    motion_text,
    selection_text,
    span_text,
)
from visclab.models.evaluation_results import (
    AutoencoderResult,
    ClassificationResult,
    ClipHeadResult,
    Evaluation,
    Header,
    HeadRange,
    RegressionResult,
    Selection,
)

PAPER_CLASSIFICATION = "Paper: 97.1 % of windows, 96.6 % of videos (5 fluids, 30 test videos)."
PAPER_REGRESSION = (
    "Per level: mean ± std over the level's test videos of each video's prediction (the "
    "mean of its windows). The paper's MAE (1.955 / 0.258 / 17.881 cP for frozen / "
    "unfrozen / unpretrained) is over windows."
)
REGRESSOR_TEXT = {
    "levels": (
        "Regressor: ridge regression of log10 cP read against the levels it was fitted "
        "on (each level's out-of-fold scores as a Gaussian); the estimate is the "
        "posterior mean of log10 cP, rising with the ridge's score and within the "
        "fitted range."
    ),
    "level-median": (
        "Regressor: ridge regression of log10 cP read as the median of the levels it was "
        "fitted on (each level's out-of-fold scores as a Gaussian); the estimate is the "
        f"posterior median level, within ±{10**MEDIAN_NUDGE_LOG10 - 1:.1%} so that it "
        "rises with the ridge's score."
    ),
    "ridge": "Regressor: ridge regression of log10 cP.",
}


def render(evaluation: Evaluation) -> str:
    """The whole report, in the order a reader goes: what, then each head, then the
    range and the selection."""
    lines = [*header_lines(evaluation.header), *autoencoder_lines(evaluation.autoencoder)]
    if evaluation.classification is not None:
        lines += classification_lines(evaluation.classification)
    if evaluation.regression is not None:
        lines += regression_lines(evaluation.regression)
    if evaluation.clip_head is not None:
        lines += clip_head_lines(evaluation.clip_head)
    lines += range_lines(evaluation.training_range)
    lines += [*selection_lines(evaluation.selection), ""]
    return "\n".join(lines)


def header_lines(header: Header) -> list[str]:
    record = header.record
    ae, dataset = record.autoencoder, record.dataset
    return [
        f"# Evaluation of run `{header.run_name}`",
        "",
        f"- dataset: `{dataset.path}` (processing config `{dataset.config_hash}`), "
        f"{dataset.videos} videos, {dataset.train_videos} train / "
        f"{dataset.val_videos if dataset.val_videos is not None else '?'} validation / "
        f"{dataset.test_videos} test, classes: {', '.join(dataset.classes)}",
        f"- input window (d, h, w): {record.input_shape}, latent {header.latent_dim}",
        f"- autoencoder: best epoch {ae.best_epoch} of {ae.epochs_done} "
        f"(stopped by {ae.stopped_by}), {ae.windows_seen} windows seen in {ae.train_s} s",
        f"- test windows evaluated: {header.windows} (window stride {header.window_stride})",
        f"- inference threads: {header.threads}",
        "",
    ]


def autoencoder_lines(result: AutoencoderResult) -> list[str]:
    sample = "windows" if result.every_window else "windows at every other start"
    lines = [
        "## Autoencoder",
        "",
        f"Test reconstruction MSE (every {result.reconstruct_every}th of the {sample}): "
        f"**{result.reconstruction_mse:.5f}**",
        "",
        "![reconstructions: input, output, thresholded](plots/reconstructions.png)",
        "",
        "PCA of the test latents (left) and one test video's windows in time order (right):",
        "",
        "![PCA of latents](plots/pca.png)",
        "",
    ]
    if result.training_curves:
        lines += ["![training curves](plots/training.png)", ""]
    return lines


def classification_lines(result: ClassificationResult) -> list[str]:
    k = len(result.classes)
    lines = [
        "## Classification (logistic regression on latents)",
        "",
        "| | count | accuracy |",
        "|---|---|---|",
        f"| windows | {result.windows} | {result.window_accuracy:.1%} |",
        f"| videos (majority vote) | {result.videos} | {result.video_accuracy:.1%} |",
        "",
        PAPER_CLASSIFICATION,
        "",
        _by_clip_third(result.by_third),
        "",
        *_misses_by_video(result),
        "| true \\ predicted | " + " | ".join(result.classes) + " |",
        "|---" * (k + 1) + "|",
        *(
            f"| {result.classes[i]} | " + " | ".join(str(x) for x in result.matrix[i]) + " |"
            for i in range(k)
        ),
        "",
        "![confusion matrix](plots/confusion.png)",
        "",
    ]
    if result.left_out_windows:
        lines.insert(
            2,
            f"({result.left_out_windows} test windows of classes absent from training are "
            "left out.)\n",
        )
    return lines


def _misses_by_video(result: ClassificationResult) -> list[str]:
    """Whether the window head errs window by window or video by video."""
    missed = result.missed_windows
    if not missed:
        return []
    in_wrong, wrong = result.missed_windows_in_wrong_videos, result.wrong_videos
    return [
        f"Of the {missed} missed windows, {in_wrong} ({in_wrong / missed:.0%}) lie in the "
        f"{wrong} video{'s' if wrong != 1 else ''} whose majority vote is wrong.",
        "",
    ]


def _by_clip_third(by_third: list[tuple[str, float, int]]) -> str:
    parts = [f"{name} {accuracy:.1%} of {windows}" for name, accuracy, windows in by_third]
    return "Window accuracy by third of the clip the window starts in: " + ", ".join(parts) + "."


def _rho(rho: float | None) -> str:
    return "—" if rho is None else f"{rho:.3f}"


def regression_lines(result: RegressionResult) -> list[str]:
    schemes = list(result.schemes)
    header = ["Level", "Label (cP)", *(f"{s} (mean ± std)" for s in schemes)]
    table = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    medians = [
        "| Level | Label (cP) | " + " | ".join(schemes) + " |",
        "|---" * (len(schemes) + 2) + "|",
    ]
    for i, (sample, label_cp) in enumerate(result.levels):
        cells = [sample, f"{label_cp:.2f}"]
        med_cells = [sample, f"{label_cp:.2f}"]
        for scheme in schemes:
            level = result.schemes[scheme].levels[i]
            cells.append(f"{level.mean_cp:.2f} ± {level.std_cp:.2f}")
            med_cells.append(f"{level.median_relative_error:.1%}")
        table.append("| " + " | ".join(cells) + " |")
        medians.append("| " + " | ".join(med_cells) + " |")
    figures = result.schemes.values()
    table += [
        "| | MAE, videos (cP) | " + " | ".join(f"{f.video_mae_cp:.3f}" for f in figures) + " |",
        "| | Spearman ρ, videos | " + " | ".join(_rho(f.spearman_rho) for f in figures) + " |",
        "| | MAE, windows (cP) | " + " | ".join(f"{f.window_mae_cp:.3f}" for f in figures) + " |",
    ]
    return [
        "## Regression (fully connected head)",
        "",
        PAPER_REGRESSION,
        "",
        *table,
        "",
        "Median relative error of the video predictions, per level:",
        "",
        *medians,
        "",
        "![predicted vs true viscosity](plots/viscosity.png)",
        "",
    ]


def clip_head_lines(result: ClipHeadResult) -> list[str]:
    read_from = (
        ""
        if result.encoder_epoch is None
        else f" (the encoder as it was after epoch {result.encoder_epoch})"
    )
    lines = [
        "## Clip head (per video, on its window latents' mean and std"
        + (", and its surface motion)" if result.motion_weight else ")"),
        "",
        f"One prediction per test video from the mean and standard deviation of the "
        f"encoder's latents{read_from} over {span_text(result.first_windows)} "
        "(every other start)"
        f"{motion_text(result.motion_weight)}; "
        f"{selection_text(result.record)} (`visclab.models.clip_head`).",
        "",
    ]
    if result.regressor in REGRESSOR_TEXT:
        lines += [REGRESSOR_TEXT[result.regressor], ""]
    if result.task == "classification":
        wrong = [
            f"{o.video_id} ({o.fluid_class}, {o.viscosity_cp:.3g} cP, taken for {o.predicted})"
            for o in result.outcomes
            if o.predicted != o.fluid_class
        ]
        return [
            *lines,
            f"Videos named right: **{result.right} of {result.videos}** ({result.accuracy:.1%}).",
            "",
            f"Wrong: {', '.join(wrong)}." if wrong else "No video was taken for another fluid.",
            "",
        ]
    return [
        *lines,
        "| Level | Label (cP) | mean ± std (cP) | median rel. error |",
        "|---|---|---|---|",
        *(
            f"| {f.sample} | {f.label_cp:.2f} | {f.mean_cp:.2f} ± {f.std_cp:.2f} "
            f"| {f.median_relative_error:.1%} |"
            for f in result.levels
        ),
        "",
        f"Spearman ρ over the {result.videos} test videos: {_rho(result.spearman_rho)}; "
        f"MAE {result.video_mae_cp:.3f} cP.",
        "",
    ]


def range_lines(ranges: list[HeadRange]) -> list[str]:
    lines = [
        "## Training range",
        "",
        "Whether each test video's features lie where the train videos' did: the "
        "Mahalanobis distance (Ledoit–Wolf-shrunk covariance) of the head's input from "
        "the train videos', against the 99th percentile of the validation videos' distances "
        "(`visclab.models.feature_range`). An answer outside it is no sound answer.",
        "",
    ]
    for head in ranges:
        known = head.known
        if not known:
            verdicts = head.verdicts
            lines.append(f"- {head.head}: {verdicts[0].text() if verdicts else 'no videos'}")
            continue
        outside = [f"{video} ({distance:.3g})" for video, distance in head.outside]
        lines.append(
            f"- {head.head}: **{head.inside} of {len(head.verdicts)}** test videos within the "
            f"training range (threshold {known[0].threshold:.3g}; largest test distance "
            f"{max(v.distance for v in known):.3g})"
            + (f"; outside: {', '.join(outside)}" if outside else "")
        )
    return [*lines, ""]


def selection_lines(selection: Selection) -> list[str]:
    """Which split chose what: the test videos are only ever seen here."""
    chosen = ["the autoencoder's best epoch"]
    if selection.has_classifier:
        c = selection.classifier_c
        chosen.append(f"the classifier's regularisation (C = {c:g})")
    if selection.has_regressors:
        chosen.append("each regressor's best epoch")
    clip, clip_note = selection.clip, ""
    if clip is not None:
        what = f"the clip head's settings ({choice_text(clip)})"
        if clip.selected_on == "val":
            chosen.append(what)
        else:
            clip_note = f" {what[0].upper()}{what[1:]}: {selection_text(clip)}."
    val = "?" if selection.val_videos is None else selection.val_videos
    return [
        "## Model selection",
        "",
        f"Chosen on the {val} validation videos: {', '.join(chosen)}.{clip_note} The "
        f"{selection.test_videos} test videos were used by this evaluation only.",
    ]

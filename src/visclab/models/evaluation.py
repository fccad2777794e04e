"""``evaluate``: the run's test-set report (``report.md``) and figures (``plots/*.png``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.stats import spearmanr
from sklearn.decomposition import PCA

from visclab.atomic_file import check_writable, make_dirs, write_text_atomic
from visclab.formats.range_verdict import RangeVerdict
from visclab.formats.run_config import DatasetRef, EvaluationStamp
from visclab.models import plots
from visclab.models.autoencoder_training import METRICS_FILE
from visclab.models.clip_head import (
    MEDIAN_NUDGE_LOG10,
    choice_text,
    dataset_motion,
    feature_rows,
    motion_text,
    selection_text,
    span_text,
)
from visclab.models.comparison import evaluated_weights
from visclab.models.data import split_rows, windows_tensor
from visclab.models.device import resolve_device, set_threads, thread_options
from visclab.models.feature_range import (
    CLIP_HEAD_RANGE_FILE,
    WINDOW_RANGE_FILE,
    load_range,
    window_range_features,
)
from visclab.models.head_data import class_labels, open_run_store, viscosity_labels
from visclab.models.latents import (
    INFERENCE_BATCH_SIZE,
    encode_and_reconstruct,
    encode_rows,
    fastest_inference_threads,
)
from visclab.models.run import CLASSIFIER_FILE, Run, autoencoder_file
from visclab.models.window_heads import classification_scores

REPORT_FILE = "report.md"
RECONSTRUCT_EVERY = 16  # the reconstruction error's sample: every 16th window


@dataclass
class Level:
    """Videos of one sample (one viscosity level), e.g. ``glycerol_50wt``."""

    sample: str
    label_cp: float
    videos: list[int]


def test_levels(store, rows: np.ndarray) -> list[Level]:
    by_sample: dict[str, list[int]] = {}
    for video in np.unique(rows[:, 0]):
        by_sample.setdefault(store.videos[int(video)].sample, []).append(int(video))
    levels = [
        Level(sample, float(np.mean([store.videos[v].viscosity_cp for v in videos])), videos)
        for sample, videos in by_sample.items()
    ]
    return sorted(levels, key=lambda level: (level.label_cp, level.sample))


def level_figure(level: Level, by_video: dict[int, float]) -> dict[str, Any]:
    """One level's figures from its videos' predictions (cP, by video index)."""
    values = np.array([by_video[v] for v in level.videos])
    relative = np.abs(values - level.label_cp) / level.label_cp
    return {
        "sample": level.sample,
        "label_cp": float(level.label_cp),
        "videos": len(values),
        "mean_cp": float(values.mean()),
        "std_cp": float(values.std()),
        "median_relative_error": float(np.median(relative)),
    }


def regression_predictions(
    run: Run, scheme: str, store, rows: np.ndarray, device: torch.device
) -> np.ndarray:
    model, norm = run.regressor(scheme, device)
    latents = torch.from_numpy(encode_rows(model.encoder, store, rows, device)).to(device)
    with torch.no_grad():
        normalized = model.head(latents).squeeze(1).float().cpu().numpy()
    return norm.decode(normalized)


def _classification(run: Run, store, rows, latents, plot_dir: Path) -> tuple[list[str], dict]:
    classifier = run.classifier()
    names = [store.videos[int(v)].fluid_class for v in rows[:, 0]]
    keep = np.array([n in classifier.classes for n in names])
    true = np.array([classifier.classes.index(n) if n in classifier.classes else -1 for n in names])
    scores = classification_scores(classifier, latents[keep], rows[keep], true[keep])
    predicted = classifier.predict(latents[keep])
    k = len(classifier.classes)
    matrix = np.zeros((k, k), dtype=np.int64)
    np.add.at(matrix, (true[keep], predicted), 1)
    plots.confusion_matrix_png(
        matrix, classifier.classes, plot_dir / "confusion.png", "test windows: confusion matrix"
    )
    lines = [
        "## Classification (logistic regression on latents)",
        "",
        "| | count | accuracy |",
        "|---|---|---|",
        f"| windows | {scores['windows']} | {scores['window_accuracy']:.1%} |",
        f"| videos (majority vote) | {scores['videos']} | {scores['video_accuracy']:.1%} |",
        "",
        "Paper: 97.1 % of windows, 96.6 % of videos (5 fluids, 30 test videos).",
        "",
        _by_clip_third(rows[keep], predicted == true[keep]),
        "",
        *_misses_by_video(int((predicted != true[keep]).sum()), scores),
        "| true \\ predicted | " + " | ".join(classifier.classes) + " |",
        "|---" * (k + 1) + "|",
        *(
            f"| {classifier.classes[i]} | " + " | ".join(str(x) for x in matrix[i]) + " |"
            for i in range(k)
        ),
        "",
        "![confusion matrix](plots/confusion.png)",
        "",
    ]
    if not keep.all():
        lines.insert(
            2,
            f"({int((~keep).sum())} test windows of classes absent from training are left out.)\n",
        )
    per_class = {
        name: len({int(v) for v, n in zip(rows[:, 0], names, strict=True) if n == name})
        for name in classifier.classes
    }
    return lines, {
        **scores,
        "confusion": matrix.tolist(),
        "classes": classifier.classes,
        "videos_per_class": per_class,
    }


def _misses_by_video(missed: int, scores: dict[str, Any]) -> list[str]:
    """Whether the window head errs window by window or video by video."""
    if not missed:
        return []
    in_wrong, wrong = scores["missed_windows_in_wrong_videos"], scores["wrong_videos"]
    return [
        f"Of the {missed} missed windows, {in_wrong} ({in_wrong / missed:.0%}) lie in the "
        f"{wrong} video{'s' if wrong != 1 else ''} whose majority vote is wrong.",
        "",
    ]


def _by_clip_third(rows: np.ndarray, correct: np.ndarray) -> str:
    """Window accuracy by where the window starts in its clip (thirds of each video's
    window starts): where in the clip the windows carry the fluid and where they do not."""
    last_start = {int(v): int(rows[rows[:, 0] == v, 1].max()) for v in np.unique(rows[:, 0])}
    third = np.array(
        [min(2, 3 * int(s) // (last_start[int(v)] + 1)) for v, s in rows[:, :2]], dtype=np.int64
    )
    parts = [
        f"{name} {correct[third == i].mean():.1%} of {int((third == i).sum())}"
        for i, name in enumerate(("first", "middle", "last"))
        if (third == i).any()
    ]
    return "Window accuracy by third of the clip the window starts in: " + ", ".join(parts) + "."


def _spearman(truth: np.ndarray, predicted: np.ndarray) -> float | None:
    """Spearman's rank correlation of the video predictions with the labels (None for
    fewer than two distinct labels or constant predictions)."""
    if len(np.unique(truth)) < 2 or len(np.unique(predicted)) < 2:
        return None
    return float(spearmanr(truth, predicted).statistic)


def _regression(
    run: Run, store, rows: np.ndarray, device: torch.device, plot_dir: Path
) -> tuple[list[str], dict]:
    schemes = run.regressor_schemes()
    levels = test_levels(store, rows)
    true_w = np.array([store.videos[int(v)].viscosity_cp for v in rows[:, 0]])
    header = ["Level", "Label (cP)", *(f"{s} (mean ± std)" for s in schemes)]
    table = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    medians = [
        "| Level | Label (cP) | " + " | ".join(schemes) + " |",
        "|---" * (len(schemes) + 2) + "|",
    ]
    series, results = {}, {}
    per_scheme_video: dict[str, dict[int, float]] = {}
    for scheme in schemes:
        pred_w = regression_predictions(run, scheme, store, rows, device)
        videos = np.unique(rows[:, 0])
        video_pred = {int(v): float(pred_w[rows[:, 0] == v].mean()) for v in videos}
        per_scheme_video[scheme] = video_pred
        v_true = np.array([store.videos[int(v)].viscosity_cp for v in videos])
        v_pred = np.array([video_pred[int(v)] for v in videos])
        series[scheme] = (true_w, pred_w, v_true, v_pred)
        results[scheme] = {
            "window_mae_cp": float(np.mean(np.abs(pred_w - true_w))),
            "video_mae_cp": float(np.mean(np.abs(v_pred - v_true))),
            "spearman_rho": _spearman(v_true, v_pred),
            "windows": len(rows),
            "videos": len(videos),
        }
    for level in levels:
        cells, med_cells = (
            [level.sample, f"{level.label_cp:.2f}"],
            [level.sample, f"{level.label_cp:.2f}"],
        )
        for scheme in schemes:
            figure = level_figure(level, per_scheme_video[scheme])
            cells.append(f"{figure['mean_cp']:.2f} ± {figure['std_cp']:.2f}")
            med_cells.append(f"{figure['median_relative_error']:.1%}")
            results[scheme].setdefault("levels", []).append(figure)
        table.append("| " + " | ".join(cells) + " |")
        medians.append("| " + " | ".join(med_cells) + " |")
    table.append(
        "| | MAE, videos (cP) | "
        + " | ".join(f"{results[s]['video_mae_cp']:.3f}" for s in schemes)
        + " |"
    )
    table.append(
        "| | Spearman ρ, videos | "
        + " | ".join(
            "—" if results[s]["spearman_rho"] is None else f"{results[s]['spearman_rho']:.3f}"
            for s in schemes
        )
        + " |"
    )
    table.append(
        "| | MAE, windows (cP) | "
        + " | ".join(f"{results[s]['window_mae_cp']:.3f}" for s in schemes)
        + " |"
    )
    plots.viscosity_png(series, plot_dir / "viscosity.png")
    lines = [
        "## Regression (fully connected head)",
        "",
        "Per level: mean ± std over the level's test videos of each video's prediction (the "
        "mean of its windows). The paper's MAE (1.955 / 0.258 / 17.881 cP for frozen / "
        "unfrozen / unpretrained) is over windows.",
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
    return lines, results


def _clip_head(
    run: Run, store, rows: np.ndarray, latents: np.ndarray, device: torch.device, batch_size: int
) -> tuple[list[str], dict, tuple[np.ndarray, list[RangeVerdict]]]:
    """The clip head on the test videos: one prediction per video."""
    head = run.clip_head()
    epoch = run.clip_head_epoch()
    wanted = feature_rows(split_rows(store, "test", run.fold))
    even = rows[:, 1] % 2 == 0
    if epoch is None and np.array_equal(rows[even], wanted):  # the window heads' latents
        clip_latents = latents[even]
    else:
        encoder = run.autoencoder(device, epoch=epoch).encoder
        clip_latents = encode_rows(encoder, store, wanted, device, batch_size)
    videos, features = head.features(
        clip_latents, wanted, dataset_motion(store), lambda video: store.videos[video].id
    )
    predicted = head.predict(features)
    clip_range = load_range(
        run,
        CLIP_HEAD_RANGE_FILE,
        head.range_dim(run.arch.latent_dim),
        autoencoder_file(epoch),
    )
    ranges = (videos, clip_range.verdicts(head.range_features(features)))
    read_from = "" if epoch is None else f" (the encoder as it was after epoch {epoch})"
    lines = [
        "## Clip head (per video, on its window latents' mean and std"
        + (", and its surface motion)" if head.motion_weight else ")"),
        "",
        f"One prediction per test video from the mean and standard deviation of the "
        f"encoder's latents{read_from} over {span_text(head.first_windows)} "
        "(every other start)"
        f"{motion_text(head.motion_weight)}; "
        f"{selection_text(run.record.clip_head)} (`visclab.models.clip_head`).",
        "",
    ]
    if head.regressor == "levels":
        lines += [
            "Regressor: ridge regression of log10 cP read against the levels it was fitted "
            "on (each level's out-of-fold scores as a Gaussian); the estimate is the "
            "posterior mean of log10 cP, rising with the ridge's score and within the "
            "fitted range.",
            "",
        ]
    elif head.regressor == "level-median":
        lines += [
            "Regressor: ridge regression of log10 cP read as the median of the levels it was "
            "fitted on (each level's out-of-fold scores as a Gaussian); the estimate is the "
            f"posterior median level, within ±{10**MEDIAN_NUDGE_LOG10 - 1:.1%} so that it "
            "rises with the ridge's score.",
            "",
        ]
    elif head.regressor == "ridge":
        lines += ["Regressor: ridge regression of log10 cP.", ""]
    if head.task == "classification":
        true = class_labels(store, videos[:, None], head.classes)
        tested = [store.videos[int(v)] for v in videos]
        wrong = [
            f"{video.id} ({head.classes[t]}, {video.viscosity_cp:.3g} cP, taken for "
            f"{head.classes[p]})"
            for video, t, p in zip(tested, true, predicted, strict=True)
            if t != p
        ]
        accuracy = float((predicted == true).mean())
        per_class = {name: int((true == i).sum()) for i, name in enumerate(head.classes)}
        lines += [
            f"Videos named right: **{int((predicted == true).sum())} of {len(videos)}** "
            f"({accuracy:.1%}).",
            "",
            f"Wrong: {', '.join(wrong)}." if wrong else "No video was taken for another fluid.",
            "",
        ]
        return (
            lines,
            {
                "task": "classification",
                "videos": len(videos),
                "video_accuracy": accuracy,
                "videos_per_class": per_class,
                "outcomes": [
                    {
                        "fluid_class": head.classes[t],
                        "viscosity_cp": video.viscosity_cp,
                        "predicted": head.classes[p],
                    }
                    for video, t, p in zip(tested, true, predicted, strict=True)
                ],
            },
            ranges,
        )
    by_video = {int(v): float(p) for v, p in zip(videos, predicted, strict=True)}
    levels = [level_figure(level, by_video) for level in test_levels(store, wanted)]
    lines += [
        "| Level | Label (cP) | mean ± std (cP) | median rel. error |",
        "|---|---|---|---|",
        *(
            f"| {f['sample']} | {f['label_cp']:.2f} | {f['mean_cp']:.2f} ± {f['std_cp']:.2f} "
            f"| {f['median_relative_error']:.1%} |"
            for f in levels
        ),
    ]
    truth = viscosity_labels(store, videos[:, None])
    rho = _spearman(truth, predicted)
    mae = float(np.mean(np.abs(predicted - truth)))
    lines += [
        "",
        f"Spearman ρ over the {len(videos)} test videos: "
        f"{'—' if rho is None else f'{rho:.3f}'}; MAE {mae:.3f} cP.",
        "",
    ]
    figures = {
        "task": "regression",
        "videos": len(videos),
        "video_mae_cp": mae,
        "spearman_rho": rho,
        "levels": levels,
    }
    return lines, figures, ranges


def _range_section(
    run: Run,
    store,
    rows: np.ndarray,
    latents: np.ndarray,
    clip_ranges: tuple[np.ndarray, list[RangeVerdict]] | None,
) -> tuple[list[str], dict[str, Any]]:
    """How many test videos each head's training range holds, and which it does not."""
    window_range = load_range(run, WINDOW_RANGE_FILE, 2 * run.arch.latent_dim, autoencoder_file())
    videos, features = window_range_features(latents, rows)
    heads = {"window heads": (videos, window_range.verdicts(features))}
    if clip_ranges is not None:
        heads["clip head"] = clip_ranges
    lines = [
        "## Training range",
        "",
        "Whether each test video's features lie where the train videos' did: the "
        "Mahalanobis distance (Ledoit–Wolf-shrunk covariance) of the head's input from "
        "the train videos', against the 99th percentile of the validation videos' distances "
        "(`visclab.models.feature_range`). An answer outside it is no sound answer.",
        "",
    ]
    summary: dict[str, Any] = {}
    for name, (head_videos, verdicts) in heads.items():
        known = [v for v in verdicts if v.in_range is not None]
        if not known:
            lines.append(f"- {name}: {verdicts[0].text() if verdicts else 'no videos'}")
            summary[name] = {"videos": len(verdicts), "in_range": None}
            continue
        inside = sum(bool(v.in_range) for v in known)
        outside = [
            f"{store.videos[int(video)].id} ({verdict.distance:.3g})"
            for video, verdict in zip(head_videos, verdicts, strict=True)
            if verdict.in_range is False
        ]
        threshold = known[0].threshold
        lines.append(
            f"- {name}: **{inside} of {len(verdicts)}** test videos within the training range "
            f"(threshold {threshold:.3g}; largest test distance "
            f"{max(v.distance for v in known):.3g})"
            + (f"; outside: {', '.join(outside)}" if outside else "")
        )
        summary[name] = {"videos": len(verdicts), "in_range": inside, "threshold": threshold}
    return [*lines, ""], summary


def _selection_note(run: Run, dataset: DatasetRef, summary: dict[str, Any]) -> list[str]:
    """Which split chose what: the test videos are only ever seen here."""
    chosen = ["the autoencoder's best epoch"]
    if run.has(CLASSIFIER_FILE):
        c = run.record.classifier.c if run.record.classifier else None
        chosen.append(f"the classifier's regularisation (C = {c:g})")
    if run.regressor_schemes():
        chosen.append("each regressor's best epoch")
    clip = run.record.clip_head
    clip_note = ""
    if clip is not None and run.has_clip_head:
        what = f"the clip head's settings ({choice_text(clip)})"
        if clip.selected_on == "val":
            chosen.append(what)
        else:
            clip_note = f" {what[0].upper()}{what[1:]}: {selection_text(clip)}."
    return [
        "## Model selection",
        "",
        f"Chosen on the {'?' if dataset.val_videos is None else dataset.val_videos} validation "
        "videos: "
        f"{', '.join(chosen)}.{clip_note} The {summary['test_videos']} test videos were used "
        "by this evaluation only.",
    ]


def _inference_threads(
    autoencoder: torch.nn.Module, run: Run, device: torch.device, num_threads: int | None
) -> str:
    """Choose (or take as given) the CPU threads evaluation runs with; say which."""
    if device.type != "cpu":
        return f"none (device {device})"
    n, options = torch.get_num_threads(), thread_options()
    if num_threads is not None:
        return f"{n} (as given)"
    omp = os.environ.get("OMP_NUM_THREADS", "").strip()
    if omp.isdecimal() and int(omp) > 0:  # torch ignores any other value
        return f"{n} (as OMP_NUM_THREADS sets)"
    if len(options) == 1:
        return f"{n} (one core)"
    choice = fastest_inference_threads(autoencoder.encoder, run.record.input_shape, options)
    return f"{choice.text()}, measured before the test windows were read"


def evaluate(
    run_path: Path | str,
    *,
    window_stride: int = 1,
    device: str = "auto",
    num_threads: int | None = None,
    batch_size: int = INFERENCE_BATCH_SIZE,
) -> Path:
    """Evaluate every trained part of the run on the test split; return ``report.md``.

    ``num_threads`` None on a CPU with more than one core (and no ``OMP_NUM_THREADS``):
    the faster of 1 thread and one per core, measured here
    (:func:`~visclab.models.latents.fastest_inference_threads`).

    Raises:
        ModelError: no autoencoder in the run, dataset changed since training.
    """
    run = Run.open(run_path)
    store = open_run_store(run)
    set_threads(num_threads)
    torch_device = resolve_device(device)
    check_writable(run.path)
    plot_dir = make_dirs(run.path / "plots")
    autoencoder = run.autoencoder(torch_device)
    threads = _inference_threads(autoencoder, run, torch_device, num_threads)
    fold = run.fold
    rows = split_rows(store, "test", fold, window_stride)
    # The classifier needs every test window's latent; without one, the autoencoder's
    # summary (reconstruction error, PCA) is as telling from every other window start.
    ae_rows = rows if run.has(CLASSIFIER_FILE) else rows[rows[:, 1] % 2 == 0]
    latents, recon_mse = encode_and_reconstruct(
        autoencoder, store, ae_rows, torch_device, batch_size, reconstruct_every=RECONSTRUCT_EVERY
    )
    summary: dict[str, Any] = {
        "test_windows": len(rows),
        "test_videos": len(np.unique(rows[:, 0])),
        "reconstruction_mse": recon_mse,
    }

    # Reconstructions: the middle window of the first test video.
    first = int(rows[0, 0])
    video_rows = rows[rows[:, 0] == first]
    sample_row = video_rows[len(video_rows) // 2 : len(video_rows) // 2 + 1]
    with torch.no_grad():
        window = windows_tensor(store, sample_row, torch_device)
        output = autoencoder(window)[0, 0].float().cpu().numpy()
    plots.reconstructions_png(
        window[0, 0].cpu().numpy(),
        output,
        plot_dir / "reconstructions.png",
        f"{store.videos[first].id}, window starting at frame {int(sample_row[0, 1])}",
    )

    # PCA of the test latents, and one video's trajectory.
    pca = PCA(n_components=2, random_state=0).fit(latents)
    points = pca.transform(latents)
    several_classes = len({store.videos[int(v)].fluid_class for v in ae_rows[:, 0]}) > 1
    groups = [
        store.videos[int(v)].fluid_class if several_classes else store.videos[int(v)].sample
        for v in ae_rows[:, 0]
    ]
    ratio = pca.explained_variance_ratio_
    order = (
        sorted(set(groups))
        if several_classes
        else [level.sample for level in test_levels(store, ae_rows)]
    )
    plots.pca_png(
        points,
        groups,
        points[ae_rows[:, 0] == first],
        store.videos[first].id,
        plot_dir / "pca.png",
        (float(ratio[0]), float(ratio[1])),
        order,
    )

    curves = {
        "autoencoder": run.path / METRICS_FILE,
        **{
            f"regressor ({s})": run.path / f"metrics-regressor-{s}.csv"
            for s in run.regressor_schemes()
        },
    }
    curves_png = plots.training_curves_png(curves, plot_dir / "training.png")

    record = run.record
    ae, dataset = record.autoencoder, record.dataset
    lines = [
        f"# Evaluation of run `{run.path.name}`",
        "",
        f"- dataset: `{dataset.path}` (processing config `{dataset.config_hash}`), "
        f"{dataset.videos} videos, {dataset.train_videos} train / "
        f"{dataset.val_videos if dataset.val_videos is not None else '?'} validation / "
        f"{dataset.test_videos} test, classes: {', '.join(dataset.classes)}",
        f"- input window (d, h, w): {record.input_shape}, latent {run.arch.latent_dim}",
        f"- autoencoder: best epoch {ae.best_epoch} of {ae.epochs_done} "
        f"(stopped by {ae.stopped_by}), {ae.windows_seen} windows seen in {ae.train_s} s",
        f"- test windows evaluated: {len(rows)} (window stride {window_stride})",
        f"- inference threads: {threads}",
        "",
        "## Autoencoder",
        "",
        f"Test reconstruction MSE (every {RECONSTRUCT_EVERY}th of the "
        f"{'windows' if len(ae_rows) == len(rows) else 'windows at every other start'}): "
        f"**{recon_mse:.5f}**",
        "",
        "![reconstructions: input, output, thresholded](plots/reconstructions.png)",
        "",
        "PCA of the test latents (left) and one test video's windows in time order (right):",
        "",
        "![PCA of latents](plots/pca.png)",
        "",
    ]
    if curves_png is not None:
        lines += ["![training curves](plots/training.png)", ""]
    if run.has(CLASSIFIER_FILE):
        section, summary["classification"] = _classification(run, store, rows, latents, plot_dir)
        lines += section
    if run.regressor_schemes():
        section, summary["regression"] = _regression(run, store, rows, torch_device, plot_dir)
        lines += section
    clip_ranges: tuple[np.ndarray, list] | None = None
    if run.has_clip_head:
        section, summary["clip_head"], clip_ranges = _clip_head(
            run, store, ae_rows, latents, torch_device, batch_size
        )
        lines += section
    section, summary["training_range"] = _range_section(run, store, ae_rows, latents, clip_ranges)
    lines += section
    lines += [*_selection_note(run, dataset, summary), ""]
    report = run.path / REPORT_FILE
    write_text_atomic(report, "\n".join(lines))
    summary["weights"] = evaluated_weights(run)
    run.record.evaluation = EvaluationStamp.model_validate(summary)
    run.save()
    return report

"""``evaluate``: the run's test-set results, computed first (:mod:`evaluation_results`),
then drawn (``plots/*.png``) and rendered (``report.md``, :mod:`evaluation_report`)."""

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
from visclab.formats.run_config import DatasetRef, EvaluationStamp
from visclab.models import plots
from visclab.models.autoencoder_training import METRICS_FILE
from visclab.models.clip_head import dataset_motion, feature_rows
from visclab.models.comparison import evaluated_weights
from visclab.models.data import split_rows, windows_tensor
from visclab.models.device import resolve_device, set_threads, thread_options
from visclab.models.evaluation_report import render
from visclab.models.evaluation_results import (
    AutoencoderResult,
    ClassificationResult,
    ClipHeadResult,
    ClipOutcome,
    Evaluation,
    Header,
    HeadRange,
    LevelResult,
    RegressionResult,
    SchemeResult,
    Selection,
)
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


def level_result(level: Level, by_video: dict[int, float]) -> LevelResult:
    """One level's figures from its videos' predictions (cP, by video index)."""
    values = np.array([by_video[v] for v in level.videos])
    relative = np.abs(values - level.label_cp) / level.label_cp
    return LevelResult(
        sample=level.sample,
        label_cp=float(level.label_cp),
        videos=len(values),
        mean_cp=float(values.mean()),
        std_cp=float(values.std()),
        median_relative_error=float(np.median(relative)),
    )


def regression_predictions(
    run: Run, scheme: str, store, rows: np.ndarray, device: torch.device
) -> np.ndarray:
    model, norm = run.regressor(scheme, device)
    latents = torch.from_numpy(encode_rows(model.encoder, store, rows, device)).to(device)
    with torch.no_grad():
        normalized = model.head(latents).squeeze(1).float().cpu().numpy()
    return norm.decode(normalized)


def _classification(run: Run, store, rows, latents) -> ClassificationResult:
    classifier = run.classifier()
    names = [store.videos[int(v)].fluid_class for v in rows[:, 0]]
    keep = np.array([n in classifier.classes for n in names])
    true = np.array([classifier.classes.index(n) if n in classifier.classes else -1 for n in names])
    scores = classification_scores(classifier, latents[keep], rows[keep], true[keep])
    predicted = classifier.predict(latents[keep])
    k = len(classifier.classes)
    matrix = np.zeros((k, k), dtype=np.int64)
    np.add.at(matrix, (true[keep], predicted), 1)
    return ClassificationResult(
        classes=classifier.classes,
        matrix=matrix,
        windows=scores["windows"],
        window_accuracy=scores["window_accuracy"],
        videos=scores["videos"],
        video_accuracy=scores["video_accuracy"],
        missed_windows=int((predicted != true[keep]).sum()),
        missed_windows_in_wrong_videos=scores["missed_windows_in_wrong_videos"],
        wrong_videos=scores["wrong_videos"],
        left_out_windows=int((~keep).sum()),
        by_third=_by_clip_third(rows[keep], predicted == true[keep]),
        videos_per_class={
            name: len({int(v) for v, n in zip(rows[:, 0], names, strict=True) if n == name})
            for name in classifier.classes
        },
    )


def _by_clip_third(rows: np.ndarray, correct: np.ndarray) -> list[tuple[str, float, int]]:
    """Window accuracy by where the window starts in its clip (thirds of each video's
    window starts): where in the clip the windows carry the fluid and where they do not."""
    last_start = {int(v): int(rows[rows[:, 0] == v, 1].max()) for v in np.unique(rows[:, 0])}
    third = np.array(
        [min(2, 3 * int(s) // (last_start[int(v)] + 1)) for v, s in rows[:, :2]], dtype=np.int64
    )
    return [
        (name, float(correct[third == i].mean()), int((third == i).sum()))
        for i, name in enumerate(("first", "middle", "last"))
        if (third == i).any()
    ]


def _spearman(truth: np.ndarray, predicted: np.ndarray) -> float | None:
    """Spearman's rank correlation of the video predictions with the labels (None for
    fewer than two distinct labels or constant predictions)."""
    if len(np.unique(truth)) < 2 or len(np.unique(predicted)) < 2:
        return None
    return float(spearmanr(truth, predicted).statistic)


def _regression(
    run: Run, store, rows: np.ndarray, device: torch.device
) -> tuple[RegressionResult, dict[str, tuple[np.ndarray, ...]]]:
    """The window regressors' results, and each scheme's (true, predicted) windows and
    videos for the viscosity plot."""
    levels = test_levels(store, rows)
    true_w = np.array([store.videos[int(v)].viscosity_cp for v in rows[:, 0]])
    videos = np.unique(rows[:, 0])
    v_true = np.array([store.videos[int(v)].viscosity_cp for v in videos])
    schemes, series = {}, {}
    for scheme in run.regressor_schemes():
        pred_w = regression_predictions(run, scheme, store, rows, device)
        video_pred = {int(v): float(pred_w[rows[:, 0] == v].mean()) for v in videos}
        v_pred = np.array([video_pred[int(v)] for v in videos])
        series[scheme] = (true_w, pred_w, v_true, v_pred)
        schemes[scheme] = SchemeResult(
            window_mae_cp=float(np.mean(np.abs(pred_w - true_w))),
            video_mae_cp=float(np.mean(np.abs(v_pred - v_true))),
            spearman_rho=_spearman(v_true, v_pred),
            windows=len(rows),
            videos=len(videos),
            levels=[level_result(level, video_pred) for level in levels],
        )
    result = RegressionResult(schemes, [(level.sample, level.label_cp) for level in levels])
    return result, series


def _clip_head(
    run: Run, store, rows: np.ndarray, latents: np.ndarray, device: torch.device, batch_size: int
) -> tuple[ClipHeadResult, HeadRange]:
    """The clip head on the test videos: one prediction per video, and their range."""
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
    video_ids = [store.videos[int(v)].id for v in videos]
    head_range = HeadRange(
        "clip head", video_ids, clip_range.verdicts(head.range_features(features))
    )
    common: dict[str, Any] = {
        "record": run.record.clip_head,
        "first_windows": head.first_windows,
        "motion_weight": head.motion_weight,
        "regressor": head.regressor,
        "encoder_epoch": epoch,
        "videos": len(videos),
    }
    if head.task == "classification":
        true = class_labels(store, videos[:, None], head.classes)
        outcomes = [
            ClipOutcome(
                video_id=store.videos[int(v)].id,
                fluid_class=head.classes[t],
                viscosity_cp=store.videos[int(v)].viscosity_cp,
                predicted=head.classes[p],
            )
            for v, t, p in zip(videos, true, predicted, strict=True)
        ]
        result = ClipHeadResult(
            task="classification", classes=list(head.classes), outcomes=outcomes, **common
        )
        return result, head_range
    by_video = {int(v): float(p) for v, p in zip(videos, predicted, strict=True)}
    truth = viscosity_labels(store, videos[:, None])
    result = ClipHeadResult(
        task="regression",
        levels=[level_result(level, by_video) for level in test_levels(store, wanted)],
        video_mae_cp=float(np.mean(np.abs(predicted - truth))),
        spearman_rho=_spearman(truth, predicted),
        **common,
    )
    return result, head_range


def _window_range(run: Run, store, rows: np.ndarray, latents: np.ndarray) -> HeadRange:
    """The window heads' training range over the test videos (their latents' summary)."""
    window_range = load_range(run, WINDOW_RANGE_FILE, 2 * run.arch.latent_dim, autoencoder_file())
    videos, features = window_range_features(latents, rows)
    video_ids = [store.videos[int(v)].id for v in videos]
    return HeadRange("window heads", video_ids, window_range.verdicts(features))


def _selection(run: Run, dataset: DatasetRef, test_videos: int) -> Selection:
    has_classifier = run.has(CLASSIFIER_FILE)
    classifier = run.record.classifier
    return Selection(
        val_videos=dataset.val_videos,
        test_videos=test_videos,
        classifier_c=classifier.c if has_classifier and classifier else None,
        has_classifier=has_classifier,
        has_regressors=bool(run.regressor_schemes()),
        clip=run.record.clip_head if run.has_clip_head else None,
    )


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
    evaluation = compute_evaluation(
        run, store, plot_dir, window_stride, torch_device, num_threads, batch_size
    )
    report = run.path / REPORT_FILE
    write_text_atomic(report, render(evaluation))
    stamp = evaluation.stamp(evaluated_weights(run))
    run.record.evaluation = EvaluationStamp.model_validate(stamp)
    run.save()
    return report


def compute_evaluation(
    run: Run,
    store,
    plot_dir: Path,
    window_stride: int,
    device: torch.device,
    num_threads: int | None,
    batch_size: int,
) -> Evaluation:
    """Every figure of the evaluation, its plots drawn into ``plot_dir``."""
    autoencoder = run.autoencoder(device)
    threads = _inference_threads(autoencoder, run, device, num_threads)
    rows = split_rows(store, "test", run.fold, window_stride)
    # The classifier needs every test window's latent; without one, the autoencoder's
    # summary (reconstruction error, PCA) is as telling from every other window start.
    ae_rows = rows if run.has(CLASSIFIER_FILE) else rows[rows[:, 1] % 2 == 0]
    latents, recon_mse = encode_and_reconstruct(
        autoencoder, store, ae_rows, device, batch_size, reconstruct_every=RECONSTRUCT_EVERY
    )
    _plot_autoencoder(autoencoder, store, rows, ae_rows, latents, device, plot_dir)
    curves = {
        "autoencoder": run.path / METRICS_FILE,
        **{
            f"regressor ({s})": run.path / f"metrics-regressor-{s}.csv"
            for s in run.regressor_schemes()
        },
    }
    curves_png = plots.training_curves_png(curves, plot_dir / "training.png")
    classification = regression = clip_head = None
    if run.has(CLASSIFIER_FILE):
        classification = _classification(run, store, rows, latents)
        plots.confusion_matrix_png(
            classification.matrix,
            classification.classes,
            plot_dir / "confusion.png",
            "test windows: confusion matrix",
        )
    if run.regressor_schemes():
        regression, series = _regression(run, store, rows, device)
        plots.viscosity_png(series, plot_dir / "viscosity.png")
    ranges = [_window_range(run, store, ae_rows, latents)]
    if run.has_clip_head:
        clip_head, clip_range = _clip_head(run, store, ae_rows, latents, device, batch_size)
        ranges.append(clip_range)
    test_videos = len(np.unique(rows[:, 0]))
    header = Header(
        run.path.name, run.record, run.arch.latent_dim, len(rows), window_stride, threads
    )
    return Evaluation(
        header=header,
        autoencoder=AutoencoderResult(
            reconstruction_mse=recon_mse,
            reconstruct_every=RECONSTRUCT_EVERY,
            every_window=len(ae_rows) == len(rows),
            training_curves=curves_png is not None,
        ),
        test_videos=test_videos,
        classification=classification,
        regression=regression,
        clip_head=clip_head,
        training_range=ranges,
        selection=_selection(run, run.record.dataset, test_videos),
    )


def _plot_autoencoder(
    autoencoder: torch.nn.Module,
    store,
    rows: np.ndarray,
    ae_rows: np.ndarray,
    latents: np.ndarray,
    device: torch.device,
    plot_dir: Path,
) -> None:
    """The reconstructions of the first test video's middle window, and the PCA of the
    test latents with that video's trajectory."""
    first = int(rows[0, 0])
    video_rows = rows[rows[:, 0] == first]
    sample_row = video_rows[len(video_rows) // 2 : len(video_rows) // 2 + 1]
    with torch.no_grad():
        window = windows_tensor(store, sample_row, device)
        output = autoencoder(window)[0, 0].float().cpu().numpy()
    plots.reconstructions_png(
        window[0, 0].cpu().numpy(),
        output,
        plot_dir / "reconstructions.png",
        f"{store.videos[first].id}, window starting at frame {int(sample_row[0, 1])}",
    )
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

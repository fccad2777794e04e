"""Benchmark: can a classifier tell the simulated lab's masks from the real ones? (issue 42)

Real: the five mask videos of ``../shared/data/vid2visc-masks`` (first 150 frames, stray
blobs dropped as ``visclab process`` imports them). Simulated: the same five fluids,
``--repetitions`` videos each, recorded as the demo records them (640 × 480, the demo's
nuisances, JPEG q90, colour segmenter; ``visclab.sim.recorded_masks``), each drawn in its
class's range. Per video the statistics of ``visclab.sim.mask_statistics``; the classifier
is an L2 logistic regression on their standardised values, cross-validated leaving one
fluid out (trained on four fluids' real and simulated videos, scored on the fifth's), and
the figure is the AUC of the pooled held-out scores (0.5: indistinguishable; target
≤ 0.65). What tells them apart: each statistic's own held-out AUC, and the standardised
weights of the classifier fitted on every video. Figures: benchmarks/README.md, "Real
against simulated masks", and docs/sim.md, "Masks that look real".

Run: ``.venv/bin/python benchmarks/bench_sim_realism.py [--repetitions 4] [--videos DIR]``
(~1 s per simulated video).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_VIDEOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "vid2visc-masks"
REAL_PIECE_FRACTION = 0.2  # ProcessingConfig.mask_piece_fraction's default
REGULARISATION_C = 1.0


def real_statistics(videos: Path) -> dict[str, np.ndarray]:
    from visclab.masks.blobs import keep_fluid_strip_clip
    from visclab.sim.calibration import REAL_VIDEO_FLUIDS, read_mask_video
    from visclab.sim.mask_statistics import CLIP_FRAMES, mask_statistics

    result = {}
    for fluid, name in REAL_VIDEO_FLUIDS.items():
        masks, _fps = read_mask_video(videos / name, CLIP_FRAMES)
        result[fluid] = mask_statistics(keep_fluid_strip_clip(masks, REAL_PIECE_FRACTION))
    return result


def simulated_statistics(fluids: list[str], repetitions: int, seed: int) -> dict[str, list]:
    from visclab.fluids import label_for_fluid
    from visclab.sim.mask_statistics import mask_statistics
    from visclab.sim.recorded_masks import simulate_recorded_masks

    result: dict[str, list] = {}
    for index, fluid in enumerate(fluids):
        rows = []
        for repetition in range(repetitions):
            draw = seed + 100 * index + repetition
            label = label_for_fluid(fluid, np.random.default_rng(draw))
            masks = simulate_recorded_masks(
                fluid, label.viscosity_cp, label.density_kg_m3, seed=draw, repetition=repetition
            )
            rows.append(mask_statistics(masks))
        result[fluid] = rows
    return result


def _classifier():
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    return make_pipeline(
        StandardScaler(),
        LogisticRegression(C=REGULARISATION_C, class_weight="balanced", max_iter=1000),
    )


def _features_and_labels(
    real: dict[str, object], simulated: dict[str, list]
) -> tuple[dict[str, list], dict[str, list]]:
    features = {f: [real[f].features()] + [s.features() for s in simulated[f]] for f in real}
    labels = {f: [1] + [0] * len(simulated[f]) for f in real}
    return features, labels


def standardised_weights(real: dict[str, object], simulated: dict[str, list]) -> np.ndarray:
    """The classifier's weight per statistic, fitted on every video (standardised
    statistics: a weight is how far one spread of that statistic moves the log-odds of
    real; positive: the real videos have more of it)."""
    features, labels = _features_and_labels(real, simulated)
    x = np.array([row for rows in features.values() for row in rows])
    y = np.array([label for rows in labels.values() for label in rows])
    model = _classifier().fit(x, y)
    return model[-1].coef_[0]


def leave_one_fluid_out_auc(
    real: dict[str, object], simulated: dict[str, list], columns: list[int] | None = None
) -> tuple[float, dict[str, float]]:
    """The pooled held-out AUC and each real video's held-out score (P(real)), on the
    statistics ``columns`` (indices into ``FEATURE_NAMES``; all by default)."""
    from sklearn.metrics import roc_auc_score

    fluids = list(real)
    features, labels = _features_and_labels(real, simulated)
    if columns is not None:
        features = {f: [x[columns] for x in rows] for f, rows in features.items()}
    scores, truth, real_scores = [], [], {}
    for held in fluids:
        train_x = np.array([x for f in fluids if f != held for x in features[f]])
        train_y = np.array([y for f in fluids if f != held for y in labels[f]])
        model = _classifier().fit(train_x, train_y)
        held_scores = model.predict_proba(np.array(features[held]))[:, 1]
        scores.extend(held_scores)
        truth.extend(labels[held])
        real_scores[held] = float(held_scores[0])
    return float(roc_auc_score(truth, scores)), real_scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repetitions", type=int, default=4, help="simulated videos per fluid")
    parser.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from visclab.sim.mask_statistics import FEATURE_NAMES

    start = time.perf_counter()
    real = real_statistics(args.videos.resolve())
    simulated = simulated_statistics(list(real), args.repetitions, args.seed)
    auc, real_scores = leave_one_fluid_out_auc(real, simulated)
    print(f"{'statistic':<26} {'real (5 videos)':>22} {'simulated':>22}")
    for name in FEATURE_NAMES:
        r = np.array([getattr(s, name) for s in real.values()])
        s = np.array([getattr(x, name) for rows in simulated.values() for x in rows])
        spread = (
            f"{r.mean():>10.4f} ± {r.std(ddof=1):<9.4f} {s.mean():>10.4f} ± {s.std(ddof=1):<9.4f}"
        )
        print(f"{name:<26} {spread}")
    spans = ("asymmetry_early_percent", "asymmetry_middle_percent", "asymmetry_late_percent")
    print("surface asymmetry per fluid, frames 0-49 / 50-99 / 100-149 (% of the strip):")
    for fluid, rows in simulated.items():
        r = " / ".join(f"{getattr(real[fluid], n):.2f}" for n in spans)
        s = " / ".join(f"{np.mean([getattr(x, n) for x in rows]):.2f}" for n in spans)
        print(f"  {fluid:<12} real {r}   simulated {s}")
    held = ", ".join(f"{f} {p:.2f}" for f, p in real_scores.items())
    print(f"held-out P(real) of each real video: {held}")
    shape = [i for i, name in enumerate(FEATURE_NAMES) if not name.startswith("asymmetry")]
    shape_auc, _ = leave_one_fluid_out_auc(real, simulated, shape)
    print(f"AUC on the mask-shape statistics alone (no asymmetry spans): {shape_auc:.3f}")
    weights = standardised_weights(real, simulated)
    print("each statistic alone (held-out AUC) and its weight in the fit on every video:")
    for i in np.argsort(-np.abs(weights)):
        alone, _ = leave_one_fluid_out_auc(real, simulated, [int(i)])
        print(f"  {FEATURE_NAMES[i]:<26} AUC {alone:.3f}   weight {weights[i]:+.2f}")
    print(
        f"AUC real vs simulated (leave one fluid out, {args.repetitions} simulated videos per "
        f"fluid): {auc:.3f}  (target ≤ 0.65; {time.perf_counter() - start:.0f} s)"
    )


if __name__ == "__main__":
    main()

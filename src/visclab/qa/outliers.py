"""Sloshing metrics of one episode and the outlier check across a sample's repetitions.

From the clip's fluid strip, per frame, the slope of the fluid's top edge (the surface
tilt), taken relative to where it comes to rest (the mean of the clip's last third): its
dominant frequency (FFT peak), its decay (RMS over the clip's middle third / over its
first third) and its early amplitude (largest deviation in the first second).
Repetitions of one sample should agree; Tukey's rule flags an episode outside
[Q1 − k·IQR, Q3 + k·IQR] of the *other* repetitions (ratios on a log scale, each spread
granted a floor) — a mislabelled bottle or a wrong fill shows here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from visclab.formats.qa_limits import QaLimits
from visclab.formats.qa_record import QaCheck, QaReport
from visclab.qa.checks import CLIP_FRAMES
from visclab.qa.episode import Episode

OUTLIER_CHECK = "outlier.sloshing"


def sloshing_metrics(ep: Episode) -> dict[str, float]:
    clip = [f for f in ep.clip_frames(CLIP_FRAMES) if f.strip is not None]
    if len(clip) < 30:
        return {}
    tilt = np.asarray([f.strip.tilt for f in clip])
    third = tilt.size // 3
    settled = tilt - tilt[-third:].mean()  # the deviation from where the surface comes to rest
    centred = tilt - tilt.mean()
    spectrum = np.abs(np.fft.rfft(centred * np.hanning(tilt.size)))
    frequencies = np.fft.rfftfreq(tilt.size, d=1.0 / ep.fps)
    peak = int(np.argmax(spectrum[1:])) + 1
    first_rms = float(np.sqrt(np.mean(settled[:third] ** 2)))
    middle_rms = float(np.sqrt(np.mean(settled[third : 2 * third] ** 2)))
    early = float(np.abs(settled[: max(int(ep.fps), 1)]).max())
    return {
        "frequency_hz": round(float(frequencies[peak]), 6),
        "decay_ratio": round(middle_rms / first_rms, 6) if first_rms > 0 else 0.0,
        "early_amplitude": round(early, 6),
    }


def _scaled(metric: str, value: float) -> float:
    """Ratios (decay, amplitude) are compared on a log scale, frequencies as they are."""
    return value if metric == "frequency_hz" else math.log(max(value, 1e-9))


def _unscaled(metric: str, value: float) -> float:
    return value if metric == "frequency_hz" else math.exp(value)


def _spread_floor(metric: str, limits: QaLimits) -> float:
    """The smallest spread a sample's repetitions are granted: one FFT bin of the clip for
    the frequency, ``outlier_min_spread_fraction`` for the ratios (a handful of nearly
    identical simulated repetitions must not make every small difference an outlier)."""
    if metric == "frequency_hz":
        return limits.outlier_frequency_floor_hz
    return math.log1p(limits.outlier_min_spread_fraction)


def outlier_check(report: QaReport, siblings: Sequence[QaReport], limits: QaLimits) -> QaCheck:
    """``report`` against the other reports of the same sample (``siblings`` may hold it
    too: it is matched by episode id and left out of the quartiles)."""
    k = limits.outlier_iqr_factor
    group = {r.episode_id: r for r in siblings if r.sample == report.sample}
    group[report.episode_id] = report
    limit = f"≤ {k:g} IQR beyond Q1–Q3"
    severity = limits.severity_of(OUTLIER_CHECK)
    if len(group) < limits.outlier_min_siblings or not report.sloshing:
        return QaCheck(
            name=OUTLIER_CHECK,
            value=0.0,
            limit=limit,
            verdict="pass",
            detail=f"{len(group)} repetition(s) of {report.sample}: not judged "
            f"(needs {limits.outlier_min_siblings})",
        )
    outside = []
    worst = 0.0
    others = [r for r in group.values() if r.episode_id != report.episode_id]
    for metric in limits.outlier_metrics:
        values = [_scaled(metric, r.sloshing[metric]) for r in others if metric in r.sloshing]
        mine = report.sloshing.get(metric)
        if mine is None or len(values) < limits.outlier_min_siblings - 1:
            continue
        q1, q3 = np.percentile(values, [25, 75])
        spread = max(float(q3 - q1), _spread_floor(metric, limits))
        distance = max(q1 - _scaled(metric, mine), _scaled(metric, mine) - q3, 0.0) / spread
        worst = max(worst, float(distance))
        if distance > k:
            low, high = _unscaled(metric, q1), _unscaled(metric, q3)
            outside.append(f"{metric} {mine:.4g} (other repetitions {low:.4g}–{high:.4g})")
    verdict = "pass" if not outside or severity == "off" else severity
    return QaCheck(
        name=OUTLIER_CHECK,
        value=round(worst, 4) if math.isfinite(worst) else math.nan,
        limit=limit,
        verdict=verdict,  # type: ignore[arg-type]
        detail="; ".join(outside) or f"{len(group)} repetitions of {report.sample}",
    )

"""Mask videos of the simulated lab as the demo's data pipeline sees them.

The demo records the simulated camera's frames as JPEG (the protocols' quality 90) and
segments them with the colour segmenter; :func:`simulate_recorded_masks` does the same
for the default push (60 N grasp, 0.30 m minimum-jerk push of the protocols' default
duration) and returns the segmented masks from the push end, the clip the paper's trimmed
real videos show. It is what ``benchmarks/bench_sim_realism.py`` sets against the real
mask videos.
"""

from __future__ import annotations

import cv2
import numpy as np

from visclab.fluids import GLYCEROL_DYE_BGR, fluid_class
from visclab.masks.segmenters.color import ColorSegmenter
from visclab.sim.calibration import pushed_lab
from visclab.sim.config import SimConfig
from visclab.sim.errors import SimError
from visclab.sim.lab import SimLab

RECORDED_RESOLUTION = (640, 480)
"""The demo's recording resolution (``visclab.demo.plan``)."""
RECORDED_JPEG_QUALITY = 90
"""The protocols' camera JPEG quality."""


def simulate_recorded_masks(
    fluid: str,
    viscosity_cp: float,
    density_kg_m3: float,
    *,
    seed: int = 0,
    repetition: int = 0,
    frames: int = 150,
    resolution: tuple[int, int] = RECORDED_RESOLUTION,
    nuisance_scale: float = 1.0,
    outline_scale: float = 1.0,
) -> np.ndarray:
    """Segmented masks (frames, H, W) uint8 0/1 of a simulated default push of ``fluid``
    (a catalog class, or "glycerol"), from the push end; ``outline_scale`` 1: with the
    calibrated outline model (the lab's default)."""
    dye = GLYCEROL_DYE_BGR if fluid == "glycerol" else fluid_class(fluid).dye_bgr
    width, height = resolution
    config = SimConfig(
        width_px=width,
        height_px=height,
        seed=seed,
        repetition=repetition,
        viscosity_cp=viscosity_cp,
        density_kg_m3=density_kg_m3,
        dye_bgr=dye,
        start_time_ns=0,
        nuisance_scale=nuisance_scale,
        outline_scale=outline_scale,
        fluid_class="" if fluid == "glycerol" else fluid,
    )
    lab, push_end_ns = pushed_lab(SimLab(config))
    segmenter = ColorSegmenter()
    quality = [int(cv2.IMWRITE_JPEG_QUALITY), RECORDED_JPEG_QUALITY]
    masks = np.empty((frames, height, width), np.uint8)
    for i in range(frames):
        lab.advance_to(push_end_ns + i * config.frame_period_ns)
        ok, encoded = cv2.imencode(".jpg", lab.render(), quality)
        if not ok:
            raise SimError("OpenCV could not JPEG-encode a simulated frame")
        masks[i] = segmenter.segment(cv2.imdecode(encoded, cv2.IMREAD_COLOR))
    return masks

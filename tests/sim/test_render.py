"""The simulated camera: determinism, nuisances, ground-truth masks a colour threshold finds."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest

from visclab import fluids
from visclab.sim.config import Nuisances, SimConfig
from visclab.sim.lab import SimLab


def _episode_frames(times_s, **config) -> tuple[SimLab, list[np.ndarray], list[np.ndarray]]:
    config.setdefault("width_px", 320)
    config.setdefault("height_px", 240)
    lab = SimLab(SimConfig(start_time_ns=1_000_000_000, **config))
    lab.command_gripper(0.0, 60.0, 0.1, True)
    lab.advance_to(lab.time_ns + 500_000_000)
    lab.command_linear_move((0.30, 0.0, 0.0), 1.0)
    start = lab.time_ns
    images, masks = [], []
    for t in times_s:
        lab.advance_to(start + int(t * 1e9))
        images.append(lab.render())
        masks.append(lab.true_fluid_mask())
    return lab, images, masks


def _digest(images: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for image in images:
        h.update(image.tobytes())
    return h.hexdigest()


def test_frames_are_bgr_uint8_at_the_configured_resolution():
    _, images, masks = _episode_frames([0.2], width_px=333, height_px=211)
    assert images[0].shape == (211, 333, 3) and images[0].dtype == np.uint8
    assert masks[0].shape == (211, 333) and masks[0].dtype == bool
    assert masks[0].sum() > 200


def test_same_seed_gives_identical_frames_and_repetitions_differ():
    times = [0.0, 0.5, 1.2, 2.0]
    _, first, _ = _episode_frames(times, seed=7, repetition=1)
    _, again, _ = _episode_frames(times, seed=7, repetition=1)
    _, other, _ = _episode_frames(times, seed=7, repetition=2)
    assert _digest(first) == _digest(again)
    assert _digest(first) != _digest(other)
    one = Nuisances.draw(SimConfig(seed=7, repetition=1, start_time_ns=0))
    two = Nuisances.draw(SimConfig(seed=7, repetition=2, start_time_ns=0))
    assert one != two
    assert abs(one.placement_dx_m) <= 0.003 and abs(one.placement_angle_rad) <= np.radians(2)
    assert 0.95 <= one.fill_factor <= 1.05 and one.jitter_amplitude_px <= 2.0


def test_the_bottle_moves_in_the_image_with_the_push():
    _, _, masks = _episode_frames([0.0, 1.5])
    before = np.nonzero(masks[0].any(axis=0))[0].mean()
    after = np.nonzero(masks[1].any(axis=0))[0].mean()
    assert after - before == pytest.approx(0.30 * 320 / 0.64, abs=4)


def _color_segment(image: np.ndarray) -> np.ndarray:
    """A plain HSV threshold: saturated, not too dark pixels are dyed fluid."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    return (hsv[..., 1] > 90) & (hsv[..., 2] > 40)


@pytest.mark.parametrize("fluid", sorted(fluids.FLUID_CLASSES))
def test_a_colour_threshold_recovers_the_true_mask(fluid: str):
    dye = fluids.FLUID_CLASSES[fluid].dye_bgr
    _, images, masks = _episode_frames([0.0, 0.5, 1.1, 1.6, 3.0], dye_bgr=dye, seed=3)
    for image, mask in zip(images, masks, strict=True):
        found = _color_segment(image)
        iou = (found & mask).sum() / (found | mask).sum()
        assert iou >= 0.95, f"{fluid}: IoU {iou:.3f}"


def test_fingers_occlude_the_fluid_in_the_mask():
    # Fill the bottle high: the surface rises behind the near finger, which hides it.
    lab, images, masks = _episode_frames([0.0], fill_ml=300.0, nuisance_scale=0.0)
    image, mask = images[0], masks[0]
    u, v = lab.renderer.camera.to_px(lab.robot_state().ee_position_m[0], lab.home_pose_m[2])
    finger = image[int(v) - 4, int(u)]
    assert finger.max() < 80  # the dark finger pad is drawn over the bottle
    assert not mask[int(v) - 4, int(u)]
    assert mask[int(v) - 4, int(u) - 20]  # the fluid beside it is visible


def test_surface_profile_is_consistent_with_the_fill():
    lab, _, _ = _episode_frames([0.0], nuisance_scale=0.0)
    x_m, height_m = lab.surface_profile()
    assert x_m.shape == height_m.shape == (64,)
    assert x_m[0] < lab.home_pose_m[0] < x_m[-1]
    assert np.allclose(height_m, lab.geometry.fill_depth_m, atol=1e-4)

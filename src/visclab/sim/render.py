"""The simulated camera: a side view of the bottle, rendered with OpenCV.

Speed comes from doing per episode what does not change per frame: the background
(white backdrop, lighting gradient, table), the bottle's translucent overlay and cap, its
soft shadow, the fluid's dyed colour field and the dark fingers are precomputed sprites
in the episode's lighting. A frame is then a copy of the background, a few sprite blends
at the bodies' pixel positions, one ``cv2.fillPoly`` of the fluid below its free surface,
and sensor noise taken from a precomputed noise bank.

Ground truth (:meth:`SceneRenderer.render` returns it with the image) is the mask of the
fluid **as visible**: fluid pixels hidden by the fingers, or by the bottle's opaque wall
lines and cap (overlay opacity ≥ 0.45), are not in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from visclab.sim.config import (
    BOTTLE_INNER_LENGTH_M,
    BOTTLE_INNER_RADIUS_M,
    BOTTLE_OUTER_DIAMETER_M,
    BOTTLE_OUTER_LENGTH_M,
    BOTTOM_RISE_FROM_FRACTION,
    Nuisances,
    SimConfig,
)

TABLE_BELOW_HOME_M = 0.10
CAMERA_AHEAD_OF_HOME_M = 0.15  # the camera looks at the middle of the default push
CAMERA_BELOW_HOME_M = 0.03
BACKDROP_LEVEL = 243.0
TABLE_LEVEL = 214.0
CAP_LENGTH_M = 0.014
CAP_RADIUS_M = 0.0145
SURFACE_SAMPLES = 64
_SHIFT_BITS = 4
_SUBPIXEL = 1 << _SHIFT_BITS
JITTER_REFERENCE_WIDTH_PX = 1920
_JITTER_PAD_PX = 3
_NOISE_ROWS_EXTRA = 64
OUTLINE_BUMP_CORRELATION_M = 0.003
OUTLINE_JITTER_CORRELATION_M = 0.004
OUTLINE_JITTER_FRAMES = 997
OUTLINE_WAVES_MODES = tuple(range(2, 9))
"""The standing waves cos(nπx/L) along the bottle that the short waves are drawn in; mode
1, the end-to-end rocking the surface motion reads, is left to the wander."""
OUTLINE_WAVES_FRAMES = 1.5  # σ of the short waves' smoothing in time, frames
OUTLINE_SETTLING_GAIN = 8.0
"""How much larger the short waves are while the bottle moves: ``outline_waves_m`` ×
(1 + gain · e^(−t/τ)), t the time since the bottle last moved (docs/sim.md, "The
surface's short waves")."""
OUTLINE_SETTLING_S = 1.3  # τ above
SETTLED_SPEED_M_S = 0.01
"""The bottle counts as moving above this speed (the push-end detector's threshold)."""
OUTLINE_WANDER_FRAMES = 3.0  # σ of the wander's smoothing in time, frames


VIEW_DISTANCE_M = {"side": 1.0, "wide": 2.0}
"""The simulated cameras (``--camera sim`` = ``sim:side``, and ``sim:wide``): the same side
view of the x–z plane, its equivalent pinhole this far in front of the bottle's plane. The
wide one, twice as far, sees twice the width (at its own resolution)."""


@dataclass(frozen=True, slots=True)
class Camera:
    """A fixed orthographic side camera on the x–z plane (pixels per metre ``scale``),
    whose equivalent pinhole stands ``distance_m`` in front of the bottle's plane."""

    width_px: int
    height_px: int
    scale_px_per_m: float
    center_x_m: float
    center_z_m: float
    distance_m: float = 1.0

    def to_px(self, x_m: float, z_m: float) -> tuple[float, float]:
        u = self.width_px / 2 + (x_m - self.center_x_m) * self.scale_px_per_m
        v = self.height_px / 2 - (z_m - self.center_z_m) * self.scale_px_per_m
        return u, v

    def intrinsics(self) -> np.ndarray:
        """A pinhole K equivalent at the bottle's plane (focal = scale × distance)."""
        f = self.scale_px_per_m * self.distance_m
        return np.array([[f, 0, self.width_px / 2], [0, f, self.height_px / 2], [0, 0, 1.0]])


@dataclass(slots=True)
class _Sprite:
    """An alpha-blended layer: ``premultiplied`` colour and ``keep`` = 255·(1 − α)."""

    premultiplied: np.ndarray  # (h, w, 3) uint8
    keep: np.ndarray  # (h, w, 3) uint8
    anchor_px: tuple[float, float]  # where the body's origin sits in the sprite
    alpha: np.ndarray  # (h, w) float32, for occlusion tests


def _lit(color_bgr: tuple[float, float, float], light: np.ndarray) -> np.ndarray:
    return np.clip(np.asarray(color_bgr, dtype=np.float32) * light, 0, 255)


class SceneRenderer:
    """Renders frames of one episode; all nuisance-dependent layers are built once."""

    def __init__(
        self,
        config: SimConfig,
        nuisances: Nuisances,
        rest_depth_m: float,
        seed: int,
        *,
        view: str = "side",
    ) -> None:
        """``view``: a key of :data:`VIEW_DISTANCE_M`; ``config``'s resolution is the
        view's, its ``view_width_m`` the side view's (a farther view sees more)."""
        distance_m = VIEW_DISTANCE_M[view]
        self.config = config
        self.nuisances = nuisances
        self.rest_depth_m = rest_depth_m
        home = config.home_position_m
        self.camera = Camera(
            config.width_px,
            config.height_px,
            config.width_px / (config.view_width_m * distance_m),
            home[0] + CAMERA_AHEAD_OF_HOME_M,
            home[2] - CAMERA_BELOW_HOME_M,
            distance_m,
        )
        self.table_height_m = home[2] - TABLE_BELOW_HOME_M
        self._seed = seed
        self._light = np.array(nuisances.white_balance, dtype=np.float32) * np.float32(
            nuisances.exposure_gain
        )
        self._angle = nuisances.placement_angle_rad
        self._built = False
        rng = np.random.default_rng(np.random.SeedSequence([seed, 11]))
        self._jitter_phase = rng.uniform(0, 2 * math.pi, size=4)
        self._jitter_freq_hz = rng.uniform(1.5, 4.5, size=4)
        self._noise_offsets = rng.integers(0, _NOISE_ROWS_EXTRA, size=997)
        self.surface_x_local_m = np.linspace(
            -BOTTLE_INNER_LENGTH_M / 2, BOTTLE_INNER_LENGTH_M / 2, SURFACE_SAMPLES
        )

    # ---- geometry ------------------------------------------------------------------
    def _bottle_to_sprite(self, points_m: np.ndarray, anchor: tuple[float, float]) -> np.ndarray:
        """Bottle-frame points (N, 2: x along axis, z up) to sprite pixels (N, 2)."""
        c, s = math.cos(self._angle), math.sin(self._angle)
        x = points_m[:, 0] * c - points_m[:, 1] * s
        z = points_m[:, 0] * s + points_m[:, 1] * c
        scale = self.camera.scale_px_per_m
        return np.stack([anchor[0] + x * scale, anchor[1] - z * scale], axis=1)

    def _poly(self, points_px: np.ndarray) -> np.ndarray:
        return np.round(points_px * _SUBPIXEL).astype(np.int32).reshape(-1, 1, 2)

    @staticmethod
    def _rect(x0: float, x1: float, z0: float, z1: float) -> np.ndarray:
        return np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1]], dtype=float)

    # ---- static layers -------------------------------------------------------------
    def _build(self) -> None:
        cfg = self.config
        scale = self.camera.scale_px_per_m
        light = self._light
        pad = _JITTER_PAD_PX
        h, w = cfg.height_px + 2 * pad, cfg.width_px + 2 * pad
        # Background: backdrop with a lighting gradient, table below TABLE_HEIGHT_M.
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        direction = self.nuisances.light_direction
        proj = ((xx - w / 2) * math.cos(direction) + (yy - h / 2) * math.sin(direction)) / (
            0.5 * math.hypot(w, h)
        )
        shade = 1.0 - self.nuisances.light_falloff * (0.5 + 0.5 * proj)
        _, table_v = self.camera.to_px(0.0, self.table_height_m)
        level = np.where(yy >= table_v + pad, TABLE_LEVEL, BACKDROP_LEVEL).astype(np.float32)
        background = level[..., None] * shade[..., None] * light[None, None, :]
        edge = round(table_v + pad)
        if 0 <= edge < h:
            background[edge : edge + max(1, int(0.002 * scale))] *= 0.85
        self._background = np.clip(background, 0, 255).astype(np.uint8)

        # Bottle sprite canvas (also holds the shadow and the fluid colour field).
        margin_m = 0.02
        half_w_m = BOTTLE_OUTER_LENGTH_M / 2 + CAP_LENGTH_M + margin_m
        half_h_m = BOTTLE_OUTER_DIAMETER_M / 2 + margin_m
        sw = math.ceil(2 * half_w_m * scale) + 2
        sh = math.ceil(2 * half_h_m * scale) + 2
        anchor = (sw / 2, sh / 2)
        self._bottle_anchor = anchor
        outer = self._rect(
            -BOTTLE_OUTER_LENGTH_M / 2,
            BOTTLE_OUTER_LENGTH_M / 2,
            -BOTTLE_OUTER_DIAMETER_M / 2,
            BOTTLE_OUTER_DIAMETER_M / 2,
        )
        cap = self._rect(
            BOTTLE_OUTER_LENGTH_M / 2,
            BOTTLE_OUTER_LENGTH_M / 2 + CAP_LENGTH_M,
            -CAP_RADIUS_M,
            CAP_RADIUS_M,
        )
        outer_px = self._poly(self._bottle_to_sprite(outer, anchor))
        cap_px = self._poly(self._bottle_to_sprite(cap, anchor))
        line = max(1, round(0.0012 * scale))

        # Soft shadow on the backdrop: the blurred silhouette, offset down and right.
        silhouette = np.zeros((sh, sw), np.float32)
        cv2.fillPoly(silhouette, [outer_px, cap_px], 1.0, cv2.LINE_AA, _SHIFT_BITS)
        offset = np.float32([[1, 0, 0.004 * scale], [0, 1, 0.006 * scale]])
        silhouette = cv2.warpAffine(silhouette, offset, (sw, sh))
        sigma = max(0.8, 0.004 * scale)
        silhouette = cv2.GaussianBlur(silhouette, (0, 0), sigma)
        multiplier = 1.0 - self.nuisances.shadow_strength * silhouette
        self._shadow = np.repeat((multiplier * 255.0)[..., None], 3, axis=2).astype(np.uint8)

        # Fluid colour field: dye over the lit backdrop, denser where the chord through
        # the cylinder is longer (the middle of the bottle's side view).
        vv = np.mgrid[0:sh, 0:sw][0].astype(np.float32)
        z_m = (anchor[1] - vv) / scale
        chord = np.sqrt(np.clip(1.0 - (z_m / BOTTLE_INNER_RADIUS_M) ** 2, 0.0, 1.0))
        alpha = (0.62 + 0.33 * chord)[..., None]
        dye = _lit(cfg.dye_bgr, light)[None, None, :]
        backdrop = _lit((BACKDROP_LEVEL,) * 3, light)[None, None, :]
        self._fluid_color = np.clip(backdrop * (1 - alpha) + dye * alpha, 0, 255).astype(np.uint8)

        # Translucent bottle: faint body, darker walls, a highlight, an opaque cap.
        color = np.zeros((sh, sw, 3), np.float32)
        a = np.zeros((sh, sw), np.float32)

        def paint(polys, value_bgr, opacity, thickness=None):
            layer = np.zeros((sh, sw), np.float32)
            if thickness is None:
                cv2.fillPoly(layer, polys, 1.0, cv2.LINE_AA, _SHIFT_BITS)
            else:
                cv2.polylines(layer, polys, True, 1.0, thickness, cv2.LINE_AA, _SHIFT_BITS)
            layer *= opacity
            value = _lit(value_bgr, light)[None, None, :]
            color[:] = color * (1 - layer[..., None]) + value * layer[..., None]
            a[:] = a * (1 - layer) + layer

        paint([outer_px], (222, 218, 214), 0.10)
        highlight = self._rect(
            -0.45 * BOTTLE_OUTER_LENGTH_M, 0.45 * BOTTLE_OUTER_LENGTH_M, 0.014, 0.017
        )
        paint([self._poly(self._bottle_to_sprite(highlight, anchor))], (255, 255, 255), 0.2)
        paint([outer_px], (118, 120, 124), 0.6, thickness=line)
        paint([cap_px], (232, 232, 232), 0.95)
        paint([cap_px], (150, 150, 150), 0.9, thickness=line)
        self._bottle = _Sprite(
            premultiplied=np.clip(color * a[..., None], 0, 255).astype(np.uint8),
            keep=np.repeat(((1 - a) * 255)[..., None], 3, axis=2).astype(np.uint8),
            anchor_px=anchor,
            alpha=a,
        )
        # Where the wall lines and the cap are this opaque, the fluid behind them is hidden.
        self._bottle_shows = (a < 0.45).astype(np.uint8)
        self._build_fingers()
        self._build_noise()
        self._build_outline()
        self._built = True

    def _build_fingers(self) -> None:
        """The near finger, the hand and the arm above it, in the hand's frame."""
        scale = self.camera.scale_px_per_m
        light = self._light
        top_m = 0.7
        half_w_m = 0.05
        fw = math.ceil(2 * half_w_m * scale) + 2
        fh = math.ceil(top_m * scale) + 2
        anchor = (fw / 2, float(fh))
        color = np.zeros((fh, fw, 3), np.float32)
        a = np.zeros((fh, fw), np.float32)
        parts = [
            (self._rect(-0.045, 0.045, 0.13, top_m), (74, 74, 76)),  # arm link
            (self._rect(-0.032, 0.032, 0.058, 0.13), (46, 46, 48)),  # Franka Hand
            (self._rect(-0.010, 0.010, 0.004, 0.058), (30, 30, 32)),  # near finger pad
        ]
        for rect, value in parts:
            px = np.stack([anchor[0] + rect[:, 0] * scale, anchor[1] - rect[:, 1] * scale], axis=1)
            layer = np.zeros((fh, fw), np.float32)
            cv2.fillPoly(layer, [self._poly(px)], 1.0, cv2.LINE_AA, _SHIFT_BITS)
            color[:] = color * (1 - layer[..., None]) + _lit(value, light) * layer[..., None]
            a[:] = np.maximum(a, layer)
        self._fingers = _Sprite(
            premultiplied=np.clip(color * a[..., None], 0, 255).astype(np.uint8),
            keep=np.repeat(((1 - a) * 255)[..., None], 3, axis=2).astype(np.uint8),
            anchor_px=anchor,
            alpha=a,
        )

    def _build_noise(self) -> None:
        cfg = self.config
        rng = np.random.default_rng(np.random.SeedSequence([self._seed, 17]))
        shape = (cfg.height_px + _NOISE_ROWS_EXTRA, cfg.width_px, 3)
        noise = rng.standard_normal(shape, dtype=np.float32) * np.float32(
            self.nuisances.noise_sigma
        )
        noise = np.clip(np.rint(noise), -255, 255)
        self._noise_pos = np.clip(noise, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-noise, 0, 255).astype(np.uint8)

    def _build_outline(self) -> None:
        """The segmentation-like outline (docs/sim.md, "Masks that look real"): the drawn
        free surface gets a fixed bumpy profile (``Nuisances.outline_bump_m`` RMS) and a
        per-frame one (``outline_jitter_m``), both smooth along the bottle; the fluid
        region's corners are then rounded by blurring it over ``edge_softness_m`` and
        cutting at ½ (a straight edge stays where it was)."""
        n = self.nuisances
        self._softness_px = n.edge_softness_m * self.camera.scale_px_per_m
        rng = np.random.default_rng(np.random.SeedSequence([self._seed, 23]))
        spacing_m = float(self.surface_x_local_m[1] - self.surface_x_local_m[0])

        def profiles(count: int, correlation_m: float, rms_m: float) -> np.ndarray:
            sigma = max(0.5, correlation_m / spacing_m)
            radius = math.ceil(3 * sigma)
            white = rng.standard_normal((count, SURFACE_SAMPLES + 2 * radius))
            kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
            smooth = np.array([np.convolve(row, kernel, mode="valid") for row in white])
            return smooth * (rms_m / max(float(smooth.std()), 1e-12))

        def smooth_in_time(series: np.ndarray, sigma_frames: float) -> np.ndarray:
            """``series`` (frames, ...) low-passed by a Gaussian of σ frames, cyclic over
            the bank, rescaled to its former RMS."""
            spectrum = np.fft.rfft(series, axis=0)
            frequency = np.fft.rfftfreq(len(series))
            gain = np.exp(-0.5 * (2 * math.pi * frequency * sigma_frames) ** 2)
            gain = gain.reshape(-1, *[1] * (series.ndim - 1))
            smooth = np.fft.irfft(spectrum * gain, len(series), axis=0)
            return smooth * (float(series.std()) / max(float(smooth.std()), 1e-12))

        self._bump_m = profiles(1, OUTLINE_BUMP_CORRELATION_M, n.outline_bump_m)[0]
        self._jitter_m = profiles(OUTLINE_JITTER_FRAMES, OUTLINE_JITTER_CORRELATION_M, 1.0)
        self._jitter_m *= n.outline_jitter_m
        # The slow wander: the first sloshing mode's shape (rear up, front down) with a
        # random amplitude smooth over OUTLINE_WANDER_FRAMES, cyclic over the bank.
        wander = smooth_in_time(rng.standard_normal(OUTLINE_JITTER_FRAMES), OUTLINE_WANDER_FRAMES)
        wander *= n.outline_wander_m / max(float(wander.std()), 1e-12)
        shape = np.cos(math.pi * (self.surface_x_local_m / BOTTLE_INNER_LENGTH_M + 0.5))
        self._jitter_m += wander[:, None] * shape[None, :]
        # The short waves: each mode's amplitude a random series that changes over a
        # frame or two, as strong as the real videos' up to mode 4 and weaker beyond.
        modes = np.array(OUTLINE_WAVES_MODES, dtype=float)
        weights = np.minimum(1.0, (4.0 / modes) ** 1.5)
        along = self.surface_x_local_m / BOTTLE_INNER_LENGTH_M + 0.5
        shapes = np.cos(math.pi * modes[:, None] * along[None, :])  # (modes, samples)
        amplitudes = rng.standard_normal((OUTLINE_JITTER_FRAMES, len(modes)))
        amplitudes = smooth_in_time(amplitudes, OUTLINE_WAVES_FRAMES) * weights
        self._waves_m = amplitudes @ shapes * n.outline_waves_m
        self._build_profile()

    def _build_profile(self) -> None:
        """The bottle's profile as the real segmentation draws it (``Nuisances``): the
        fluid raised under the pads (at the hand, which holds the bottle at its home x),
        and the bottom edge rising from :data:`BOTTOM_RISE_FROM_FRACTION` of the length to
        the shoulder end."""
        n = self.nuisances
        x = self.surface_x_local_m
        grasp_x_m = -n.placement_dx_m
        self._bulge_m = n.grasp_bulge_m * np.exp(
            -0.5 * ((x - grasp_x_m) / n.grasp_bulge_sigma_m) ** 2
        )
        rise_from_m = (BOTTOM_RISE_FROM_FRACTION - 0.5) * BOTTLE_INNER_LENGTH_M
        ramp = np.clip((x - rise_from_m) / (BOTTLE_INNER_LENGTH_M / 2 - rise_from_m), 0, 1)
        self._bottom_m = -BOTTLE_INNER_RADIUS_M + n.bottom_rise_m * ramp

    def drawn_elevation_m(
        self, eta_m: np.ndarray, frame_index: int, still_for_s: float
    ) -> np.ndarray:
        """The free surface as the outline draws it: η plus the outline's bumps, the
        bulge under the pads, the per-frame jitter and the short waves, larger while the
        bottle has only just stopped (``still_for_s``: seconds since it last moved)."""
        settling = 1.0 + OUTLINE_SETTLING_GAIN * math.exp(
            -max(still_for_s, 0.0) / OUTLINE_SETTLING_S
        )
        frame = frame_index % OUTLINE_JITTER_FRAMES
        drawn = eta_m + self._bump_m + self._bulge_m + self._jitter_m[frame]
        return drawn + settling * self._waves_m[frame]

    def _rounded(self, polygon: np.ndarray) -> np.ndarray:
        """The fluid region (uint8 0/1) with its corners rounded over the softness."""
        if self._softness_px < 0.3:
            return polygon
        # Only the polygon's box and a 3σ margin can change: blurred there alone.
        x, y, width, height = cv2.boundingRect(polygon)
        if width == 0:
            return polygon
        margin = math.ceil(3 * self._softness_px)
        rows = slice(max(y - margin, 0), y + height + margin)
        cols = slice(max(x - margin, 0), x + width + margin)
        box = polygon[rows, cols].astype(np.float32)
        # A wide blur is taken at a reduced scale (the blurred ramp is smooth, so its ½
        # crossing survives the linear upsampling to well under a pixel).
        factor = max(1, int(self._softness_px / 3))
        size = (box.shape[1], box.shape[0])
        if factor > 1:
            small = (max(1, size[0] // factor), max(1, size[1] // factor))
            box = cv2.resize(box, small, interpolation=cv2.INTER_AREA)
        sigma = self._softness_px * box.shape[1] / size[0]
        soft = cv2.GaussianBlur(box, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
        if factor > 1:
            soft = cv2.resize(soft, size, interpolation=cv2.INTER_LINEAR)
        rounded = np.zeros_like(polygon)
        rounded[rows, cols] = soft > 0.5
        return rounded

    # ---- per frame -----------------------------------------------------------------
    def jitter_px(self, time_s: float) -> tuple[int, int]:
        # The shake is a property of the camera mount, the same share of the picture at
        # any resolution: its amplitude is given in pixels of the paper's 1920 px frame.
        scale = self.config.width_px / JITTER_REFERENCE_WIDTH_PX
        amp = min(self.nuisances.jitter_amplitude_px * scale, float(_JITTER_PAD_PX))
        if amp <= 0:
            return 0, 0
        f, p = self._jitter_freq_hz, self._jitter_phase
        jx = (
            0.5
            * amp
            * (
                math.sin(2 * math.pi * f[0] * time_s + p[0])
                + math.sin(2 * math.pi * f[1] * time_s + p[1])
            )
        )
        jz = (
            0.5
            * amp
            * (
                math.sin(2 * math.pi * f[2] * time_s + p[2])
                + math.sin(2 * math.pi * f[3] * time_s + p[3])
            )
        )
        return round(jx), round(jz)

    def _place(
        self, sprite_shape: tuple[int, int], anchor: tuple[float, float], u: float, v: float
    ) -> tuple[slice, slice, slice, slice] | None:
        """Frame and sprite slices where a sprite anchored at (u, v) overlaps the frame."""
        sh, sw = sprite_shape
        x0 = round(u - anchor[0])
        y0 = round(v - anchor[1])
        fx0, fy0 = max(x0, 0), max(y0, 0)
        fx1 = min(x0 + sw, self.config.width_px)
        fy1 = min(y0 + sh, self.config.height_px)
        if fx0 >= fx1 or fy0 >= fy1:
            return None
        return (
            slice(fy0, fy1),
            slice(fx0, fx1),
            slice(fy0 - y0, fy1 - y0),
            slice(fx0 - x0, fx1 - x0),
        )

    @staticmethod
    def _blend(frame: np.ndarray, sprite: _Sprite, where) -> None:
        fy, fx, sy, sx = where
        roi = frame[fy, fx]
        kept = cv2.multiply(roi, sprite.keep[sy, sx], scale=1 / 255)
        frame[fy, fx] = cv2.add(kept, sprite.premultiplied[sy, sx])

    def surface_polygon_m(self, eta_m: np.ndarray) -> np.ndarray:
        """Fluid outline in the bottle frame (N+2, 2): free surface, then the bottom.

        The surface is level in the world, so a bottle tilted by the placement angle
        sees it tilted by minus that angle.
        """
        x = self.surface_x_local_m
        z_rest = -BOTTLE_INNER_RADIUS_M + self.rest_depth_m
        z = z_rest - x * math.tan(self._angle) + eta_m
        z = np.clip(z, -BOTTLE_INNER_RADIUS_M, BOTTLE_INNER_RADIUS_M)
        if self.nuisances.bottom_rise_m > 0:
            return self._profiled_polygon_m(x, z)
        top = np.stack([x, z], axis=1)
        bottom = np.array(
            [
                [BOTTLE_INNER_LENGTH_M / 2, -BOTTLE_INNER_RADIUS_M],
                [-BOTTLE_INNER_LENGTH_M / 2, -BOTTLE_INNER_RADIUS_M],
            ]
        )
        return np.concatenate([top, bottom], axis=0)

    def _profiled_polygon_m(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """:meth:`surface_polygon_m` with the bottle's profile: the bottom follows its
        rise and the surface stays on or above it."""
        bottom = self._bottom_m
        top = np.stack([x, np.maximum(z, bottom)], axis=1)
        return np.concatenate([top, np.stack([x, bottom], axis=1)[::-1]], axis=0)

    def render(
        self,
        time_s: float,
        frame_index: int,
        bottle_xz_m: tuple[float, float],
        hand_xz_m: tuple[float, float],
        eta_m: np.ndarray,
        *,
        still_for_s: float,
        with_noise: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The image (H, W, 3) BGR uint8 and the visible-fluid mask (H, W) bool;
        ``still_for_s``: seconds since the bottle last moved."""
        if not self._built:
            self._build()
        cfg = self.config
        pad = _JITTER_PAD_PX
        jx, jz = self.jitter_px(time_s)
        frame = self._background[
            pad + jz : pad + jz + cfg.height_px, pad + jx : pad + jx + cfg.width_px
        ].copy()
        mask = np.zeros((cfg.height_px, cfg.width_px), np.uint8)
        u, v = self.camera.to_px(*bottle_xz_m)
        u -= jx
        v -= jz
        shape = self._shadow.shape[:2]
        where = self._place(shape, self._bottle_anchor, u, v)
        if where is not None:
            fy, fx, sy, sx = where
            frame[fy, fx] = cv2.multiply(frame[fy, fx], self._shadow[sy, sx], scale=1 / 255)
            local = np.zeros(shape, np.uint8)
            drawn = self.drawn_elevation_m(eta_m, frame_index, still_for_s)
            outline = self._bottle_to_sprite(self.surface_polygon_m(drawn), self._bottle_anchor)
            cv2.fillPoly(local, [self._poly(outline)], 1, cv2.LINE_8, _SHIFT_BITS)
            local = self._rounded(local)
            local_roi = local[sy, sx]
            np.copyto(frame[fy, fx], self._fluid_color[sy, sx], where=local_roi[..., None] > 0)
            mask[fy, fx] = local_roi & self._bottle_shows[sy, sx]
            self._blend(frame, self._bottle, where)
        hu, hv = self.camera.to_px(*hand_xz_m)
        hu -= jx
        hv -= jz
        where = self._place(self._fingers.alpha.shape, self._fingers.anchor_px, hu, hv)
        if where is not None:
            self._blend(frame, self._fingers, where)
            fy, fx, sy, sx = where
            occluded = self._fingers.alpha[sy, sx] >= 0.5
            mask[fy, fx][occluded] = 0
        if with_noise:
            offset = int(self._noise_offsets[frame_index % len(self._noise_offsets)])
            rows = slice(offset, offset + cfg.height_px)
            cv2.add(frame, self._noise_pos[rows], dst=frame)
            cv2.subtract(frame, self._noise_neg[rows], dst=frame)
        return frame, mask.astype(bool)

"""``predict``: class and/or viscosity for one episode log or mask video."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visclab.models.classifier import majority_vote
from visclab.models.clip_head import FEATURE_STRIDE, MOTION_FRAMES
from visclab.models.data import frames_to_windows
from visclab.models.device import resolve_device
from visclab.models.errors import ModelError
from visclab.models.feature_range import (
    CLIP_HEAD_RANGE_FILE,
    WINDOW_RANGE_FILE,
    HeadRange,
    RangeVerdict,
    load_range,
    window_range_features,
)
from visclab.models.inference import load_heads
from visclab.models.latents import encode_windows
from visclab.models.run import Run, autoencoder_file
from visclab.path_problems import why_unusable
from visclab.processing import processed_clip_from_log, processed_clip_from_mask_video

MASK_VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov")


@dataclass
class Prediction:
    """Per-window series and the video-level values (majority vote / mean)."""

    source: str
    frames: int
    window: int
    window_starts: np.ndarray
    classes: list[str] | None = None
    window_class_probs: np.ndarray | None = None  # (n, K)
    fluid_class: str | None = None
    class_vote_share: float | None = None
    scheme: str | None = None
    window_viscosity_cp: np.ndarray | None = None  # (n,)
    viscosity_cp: float | None = None
    viscosity_std_cp: float | None = None
    clip_head_fluid_class: str | None = None  # the run's clip head, one call per video
    clip_head_viscosity_cp: float | None = None
    clip_head_skipped: str | None = None  # why the clip head made no call for this clip
    window_range: RangeVerdict | None = None  # the window heads' answers' verdict
    clip_head_range: RangeVerdict | None = None  # the clip head's answer's verdict

    @property
    def window_classes(self) -> list[str] | None:
        if self.window_class_probs is None or self.classes is None:
            return None
        return [self.classes[i] for i in self.window_class_probs.argmax(axis=1)]

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "source": self.source,
            "frames": self.frames,
            "window": self.window,
            "windows": len(self.window_starts),
        }
        if self.window_class_probs is not None:
            data["classification"] = {
                "fluid_class": self.fluid_class,
                "vote_share": self.class_vote_share,
                "classes": self.classes,
                "window_classes": self.window_classes,
                "window_probabilities": np.round(self.window_class_probs, 5).tolist(),
            }
        if self.window_range is not None:
            data["window_heads_range"] = self.window_range.to_dict()
        if self.window_viscosity_cp is not None:
            data["regression"] = {
                "scheme": self.scheme,
                "viscosity_cp": self.viscosity_cp,
                "std_cp": self.viscosity_std_cp,
                "window_viscosity_cp": np.round(self.window_viscosity_cp, 5).tolist(),
            }
        if self.clip_head_fluid_class is not None or self.clip_head_viscosity_cp is not None:
            data["clip_head"] = {
                "fluid_class": self.clip_head_fluid_class,
                "viscosity_cp": self.clip_head_viscosity_cp,
                "range": None if self.clip_head_range is None else self.clip_head_range.to_dict(),
            }
        elif self.clip_head_skipped is not None:
            data["clip_head"] = {"skipped": self.clip_head_skipped}
        return data


def _check_source(source: Path) -> None:
    """Say exactly what is wrong with a source that is not a readable file."""
    if source.is_dir():
        raise ModelError(
            f"{source} is a folder: predict takes one episode .mcap or one mask video "
            "(give one file inside it)"
        )
    if not source.is_file():
        raise ModelError(f"{source} {why_unusable(source)}: give an episode .mcap or a mask video")


def load_clip(source: Path, processing_config, *, dataset_kind: str | None = "logs"):
    """The source's clip (a :class:`~visclab.processing.runner.ProcessedClip`: its
    (D, h, w) uint8 frames and its surface motion), processed exactly as the run's
    dataset was.

    A mask video given to a run trained on episode logs comes from another camera than
    the dataset's, so its crop scale is derived from its own fluid span (the same pixels
    per cm of scene), not taken over in the dataset camera's pixels.
    """
    _check_source(source)
    suffix = source.suffix.lower()
    if suffix == ".mcap":
        return processed_clip_from_log(source, processing_config)
    if suffix in MASK_VIDEO_SUFFIXES:
        if dataset_kind != "mask_videos":
            processing_config = processing_config.for_another_camera()
        return processed_clip_from_mask_video(source, processing_config)
    raise ModelError(
        f"{source}: unknown input type {suffix!r}: give an episode log (.mcap) or a mask "
        f"video ({', '.join(MASK_VIDEO_SUFFIXES)})"
    )


class Predictor:
    """A run's heads, loaded once, for the predictions of many clips (``predict``, and the
    live estimate's final answer at each ``settle_end``)."""

    def __init__(
        self, run_path: Path | str, *, scheme: str | None = None, device: str = "auto"
    ) -> None:
        self.device = resolve_device(device)
        self.run, self.class_head, self.viscosity_head = load_heads(
            run_path, scheme=scheme, device=self.device
        )
        self.clip_head = self.run.clip_head() if self.run.has_clip_head else None
        latent_dim = self.run.arch.latent_dim
        self.window_range = load_range(
            self.run, WINDOW_RANGE_FILE, 2 * latent_dim, autoencoder_file()
        )
        self.clip_range = HeadRange(None)
        if self.clip_head is not None:
            self.clip_range = load_range(
                self.run,
                CLIP_HEAD_RANGE_FILE,
                self.clip_head.range_dim(latent_dim),
                autoencoder_file(self.run.clip_head_epoch()),
            )
        self._best_encoder = None if self.class_head is None else self.class_head.encoder

    def _window_verdict(self, windows: np.ndarray, latents: np.ndarray | None) -> RangeVerdict:
        """The window heads' verdict: the best encoder's latents (the classifier's where
        it has them) against the window range."""
        if self.window_range.fitted is None:
            return RangeVerdict.unknown(self.window_range.reason)
        starts = np.arange(0, len(windows), FEATURE_STRIDE)
        if latents is None:
            if self._best_encoder is None:
                self._best_encoder = self.run.autoencoder(self.device).encoder
            latents = encode_windows(self._best_encoder, windows[starts], self.device)
        else:
            latents = latents[starts]
        rows = np.stack([np.zeros_like(starts), starts], axis=1)
        return self.window_range.verdict(window_range_features(latents, rows)[1])

    def predict_clip(
        self,
        clip: np.ndarray,
        *,
        source: str = "clip",
        surface_motion_percent: tuple[float, ...] | None = None,
        motion_problem: str | None = None,
    ) -> Prediction:
        """See :func:`predict_clip`."""
        run, class_head, viscosity_head = self.run, self.class_head, self.viscosity_head
        torch_device = self.device
        window, *frame_shape = run.record.input_shape
        expected = tuple(frame_shape)
        if tuple(clip.shape[1:]) != expected:
            raise ModelError(
                f"{source}: frames are {tuple(clip.shape[1:])} pixels, the run expects "
                f"{expected}: process it with the run's dataset config"
            )
        windows = frames_to_windows(np.asarray(clip), window)
        prediction = Prediction(
            source=source,
            frames=int(clip.shape[0]),
            window=window,
            window_starts=np.arange(len(windows)),
        )
        class_latents = None
        if class_head is not None:
            class_latents = encode_windows(class_head.encoder, windows, torch_device)
            probs = class_head.classifier.predict_proba(class_latents)
            classes = class_head.classifier.classes
            winner, share = majority_vote(probs.argmax(axis=1), len(classes))
            prediction.classes = classes
            prediction.window_class_probs = probs
            prediction.fluid_class = classes[winner]
            prediction.class_vote_share = share
        if viscosity_head is not None:
            latents = encode_windows(viscosity_head.encoder, windows, torch_device)
            with torch.no_grad():
                normalized = viscosity_head.head(torch.from_numpy(latents).to(torch_device))
            values = viscosity_head.normalization.decode(normalized.squeeze(1).cpu().numpy())
            prediction.scheme = viscosity_head.scheme
            prediction.window_viscosity_cp = values
            prediction.viscosity_cp = float(values.mean())
            prediction.viscosity_std_cp = float(values.std())
        prediction.window_range = self._window_verdict(windows, class_latents)
        head = self.clip_head
        if head is not None:
            if head.motion_weight and surface_motion_percent is None:
                # A clip without its surface motion keeps its window predictions.
                prediction.clip_head_skipped = _why_no_motion(source, len(clip), motion_problem)
            else:
                _clip_head_prediction(
                    run,
                    head,
                    surface_motion_percent,
                    windows,
                    torch_device,
                    prediction,
                    class_latents,
                    self.clip_range,
                )
        return prediction


def predict_clip(
    run_path: Path | str,
    clip: np.ndarray,
    *,
    source: str = "clip",
    scheme: str | None = None,
    device: str = "auto",
    surface_motion_percent: tuple[float, ...] | None = None,
    motion_problem: str | None = None,
) -> Prediction:
    """Predict from an already processed (D, h, w) clip; ``surface_motion_percent`` is the
    motion its processing measured (a dataset entry's, or :func:`load_clip`'s), which a
    clip head may read: without it such a head makes no call and says why
    (``motion_problem``: why processing could not measure it)."""
    return Predictor(run_path, scheme=scheme, device=device).predict_clip(
        clip,
        source=source,
        surface_motion_percent=surface_motion_percent,
        motion_problem=motion_problem,
    )


def _clip_head_prediction(
    run,
    head,
    motion: tuple[float, ...] | None,
    windows: np.ndarray,
    device,
    prediction: Prediction,
    latents: np.ndarray | None,
    clip_range: HeadRange,
) -> None:
    """The clip head's call; the classifier's ``latents`` (the best encoder's) serve a head
    that reads that encoder."""
    epoch = run.clip_head_epoch()
    starts = np.arange(0, len(windows), FEATURE_STRIDE)
    if latents is None or epoch is not None:
        encoder = run.autoencoder(device, epoch=epoch).encoder
        latents = encode_windows(encoder, windows[starts], device)
    else:
        latents = latents[starts]
    rows = np.stack([np.zeros_like(starts), starts], axis=1)
    _, features = head.features(latents, rows, lambda _video: motion)
    value = head.predict(features)[0]
    prediction.clip_head_range = clip_range.verdict(head.range_features(features))
    if head.task == "classification":
        prediction.clip_head_fluid_class = head.classes[int(value)]
    else:
        prediction.clip_head_viscosity_cp = float(value)


def _why_no_motion(source: str, frames: int, problem: str | None) -> str:
    if problem is not None:
        return f"{source}: the surface motion that the clip head reads: {problem}"
    if frames < MOTION_FRAMES:
        return (
            f"{source}: its {frames} frames are too short for the surface motion that the "
            f"clip head reads ({MOTION_FRAMES} frames)"
        )
    return (
        f"{source} came without the surface motion that the clip head reads (processing "
        "measures it on the masks before the resize: predict from the episode log or mask "
        "video itself, or give the dataset entry's)"
    )


def predict(
    run: Path | str, source: Path | str, *, scheme: str | None = None, device: str = "auto"
) -> Prediction:
    """Class (majority vote) and/or viscosity (mean of windows) for a log or mask video.

    The source is processed with the run's dataset config (``clip_from_log`` for .mcap,
    ``clip_from_mask_video`` for mask videos), so it sees exactly the training pipeline.
    """
    source = Path(source)
    opened = Run.open(run)
    clip = load_clip(source, opened.processing_config(), dataset_kind=opened.record.dataset.kind)
    return predict_clip(
        run,
        clip.frames,
        source=str(source),
        scheme=scheme,
        device=device,
        surface_motion_percent=clip.surface_motion_percent,
        motion_problem=clip.motion_problem,
    )

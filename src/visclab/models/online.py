"""``OnlineEstimator``: an estimate for every new window of a live stream of masks.

The first encoder stage is computed incrementally. With temporal padding 0 (the paper's
first stage), each output time slice of the 5³ convolution depends on 5 consecutive
frames only, and BatchNorm (eval) and ReLU are per element, and a 2³ max-pool equals a
spatial 2² max per slice followed by a max over slice pairs. So each new frame costs one
slice of the first convolution instead of the whole window; the window's remaining
stages run on the window (through oneDNN directly: see :func:`_conv3d`). The result
equals ``encoder(window)`` up to float rounding (tested). ``benchmarks/bench_infer.py``
measures the per-frame latency.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from visclab.models.architecture import Encoder
from visclab.models.errors import ModelError
from visclab.models.inference import load_heads


class StreamingEncoder:
    """Feeds frames one at a time; ``push`` returns the latent of each full window."""

    def __init__(self, encoder: Encoder) -> None:
        self.encoder = encoder.eval()
        arch = encoder.arch
        self.window = arch.input_shape[0]
        self.incremental = arch.paddings[0] == 0 and arch.pool == 2
        first = encoder.features[0]
        self.conv, self.norm = first[0], first[1]
        self.kernel = arch.kernels[0]
        self.slices_per_window = (self.window - self.kernel + 1) // 2 * 2
        self.frames: deque[torch.Tensor] = deque(maxlen=self.window)
        self.slices: deque[torch.Tensor] = deque(maxlen=self.window - self.kernel + 1)

    def reset(self) -> None:
        self.frames.clear()
        self.slices.clear()

    @torch.inference_mode()
    def push(self, frame: torch.Tensor) -> torch.Tensor | None:
        """``frame`` (h, w) float32; returns the (L,) latent once ``window`` frames are in."""
        self.frames.append(frame)
        if not self.incremental:
            if len(self.frames) < self.window:
                return None
            window = torch.stack(tuple(self.frames))[None, None]
            return self.encoder(window)[0]
        if len(self.frames) >= self.kernel:
            recent = torch.stack(tuple(self.frames)[-self.kernel :])[None, None]
            sliced = F.relu(self.norm(self.conv(recent)))  # (1, C, 1, h', w')
            self.slices.append(F.max_pool3d(sliced, kernel_size=(1, 2, 2)))
        if len(self.frames) < self.window:
            return None
        stacked = torch.cat(tuple(self.slices)[: self.slices_per_window], dim=2)
        features = F.max_pool3d(stacked, kernel_size=(2, 1, 1))
        for stage in self.encoder.features[1:]:
            conv, norm, _, pool = stage
            features = pool(F.relu(norm(_conv3d(conv, features))))
        return self.encoder.fc(torch.flatten(features, start_dim=1))[0]


def _conv3d(conv: nn.Conv3d, x: torch.Tensor) -> torch.Tensor:
    """``conv(x)``, through oneDNN directly on CPU: for a batch of one window PyTorch
    picks its slow reference kernel, 2–3× slower than oneDNN's for these shapes."""
    if x.device.type == "cpu" and x.dtype == torch.float32 and torch.backends.mkldnn.is_available():
        return torch.ops.aten.mkldnn_convolution(
            x.contiguous(),
            conv.weight,
            conv.bias,
            list(conv.padding),
            list(conv.stride),
            list(conv.dilation),
            conv.groups,
        )
    return conv(x)


@dataclass
class Estimate:
    """The estimate for the window that ends with frame ``frame_index``."""

    frame_index: int
    window_start: int
    fluid_class: str | None = None
    class_probs: dict[str, float] | None = None
    viscosity_cp: float | None = None
    running_fluid_class: str | None = None  # majority vote over the windows so far
    running_viscosity_cp: float | None = None  # mean over the windows so far
    windows: int = 0
    latency_s: float = 0.0


class OnlineEstimator:
    """Segmented frames in, one :class:`Estimate` per new full window out.

    ``task``: ``"viscosity"`` (a regressor), ``"class"`` (the classifier) or ``"auto"``
    (every head the run has). Run it with ``torch.set_num_threads(1)`` beside a
    recording: one window costs a few ms on one core.
    """

    def __init__(
        self,
        run: Path | str,
        *,
        task: Literal["auto", "class", "viscosity"] = "auto",
        scheme: str | None = None,
    ) -> None:
        if task not in ("auto", "class", "viscosity"):
            raise ModelError(f"unknown task {task!r}: use auto, class or viscosity")
        self.run, class_head, viscosity_head = load_heads(
            run,
            want_class=task in ("auto", "class"),
            want_viscosity=task in ("auto", "viscosity"),
            scheme=scheme,
            device="cpu",
        )
        if task == "class" and class_head is None:
            raise ModelError(f"run {run} has no classifier: run `visclab train classifier {run}`")
        if task == "viscosity" and viscosity_head is None:
            raise ModelError(f"run {run} has no regressor: run `visclab train regressor {run}`")
        self.class_head, self.viscosity_head = class_head, viscosity_head
        self.window, height, width = self.run.record.input_shape
        self.frame_shape = (height, width)
        self.scheme = viscosity_head.scheme if viscosity_head else None
        self._class_stream = StreamingEncoder(class_head.encoder) if class_head else None
        self._visc_stream = StreamingEncoder(viscosity_head.encoder) if viscosity_head else None
        # A frozen regressor's encoder is the autoencoder's: encode each window once.
        self._shared = (
            class_head is not None
            and viscosity_head is not None
            and _same_weights(class_head.encoder, viscosity_head.encoder)
        )
        if self._shared:
            self._visc_stream = None
        self.reset()

    def reset(self) -> None:
        """Start a new video."""
        self._restart_windows()
        self.frame_index = -1
        self._votes: Counter[str] = Counter()
        self._viscosities: list[float] = []

    def skip(self, frames: int = 1) -> None:
        """``frames`` frames of the video are missing: no window spans them (the next one
        starts after them); the running vote and mean go on."""
        self._restart_windows()
        self.frame_index += frames

    def _restart_windows(self) -> None:
        for stream in (self._class_stream, self._visc_stream):
            if stream is not None:
                stream.reset()

    def push(self, mask_frame: np.ndarray) -> Estimate | None:
        """Add one (h, w) mask (bool, or 0/1, or 0/255 uint8); an estimate per full window."""
        started = time.perf_counter()
        mask = np.asarray(mask_frame)
        if mask.shape != self.frame_shape:
            raise ModelError(
                f"mask frame has shape {mask.shape}, the run expects {self.frame_shape}: "
                "crop and resize it as the dataset was (processing config)"
            )
        frame = torch.from_numpy((mask > 0).astype(np.float32))
        self.frame_index += 1
        class_latent = self._class_stream.push(frame) if self._class_stream else None
        visc_latent = self._visc_stream.push(frame) if self._visc_stream else None
        if self._shared:
            visc_latent = class_latent
        if class_latent is None and visc_latent is None:
            return None
        estimate = Estimate(
            frame_index=self.frame_index, window_start=self.frame_index - self.window + 1
        )
        if class_latent is not None and self.class_head is not None:
            classifier = self.class_head.classifier
            probs = classifier.predict_proba(class_latent.numpy()[None])[0]
            best = classifier.classes[int(probs.argmax())]
            self._votes[best] += 1
            estimate.fluid_class = best
            estimate.class_probs = {
                c: float(p) for c, p in zip(classifier.classes, probs, strict=True)
            }
            estimate.running_fluid_class = _vote(self._votes, classifier.classes)
        if visc_latent is not None and self.viscosity_head is not None:
            with torch.inference_mode():
                normalized = self.viscosity_head.head(visc_latent[None])[0, 0].item()
            value = float(self.viscosity_head.normalization.decode(np.array([normalized]))[0])
            self._viscosities.append(value)
            estimate.viscosity_cp = value
            estimate.running_viscosity_cp = float(np.mean(self._viscosities))
        estimate.windows = max(sum(self._votes.values()), len(self._viscosities))
        estimate.latency_s = time.perf_counter() - started
        return estimate


def _same_weights(a: nn.Module, b: nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def _vote(votes: Counter[str], classes: list[str]) -> str:
    """Majority; ties go to the class listed first (as the offline vote does)."""
    top = max(votes.values())
    return next(c for c in classes if votes.get(c, 0) == top)

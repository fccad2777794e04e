"""User segmentation networks: TorchScript (``.pt``) or ONNX (``.onnx``) files.

I/O contract (both formats):

* **input**: float32 tensor ``N × 3 × H × W``, **RGB** channel order, values in
  ``[0, 1]`` (the BGR camera image divided by 255 and reordered), at the decoded frame
  size (``H × W`` of the JPEG at the chosen reduced decode). An ONNX model's first input
  is used, whatever its name; dynamic or fixed ``N`` both work (frames go one by one
  when ``N`` is fixed to 1).
* **output**: the first output, ``N × 1 × h × w`` (or ``N × h × w``) fluid scores,
  ``logits`` (default; fluid where ``sigmoid(logit) > model_threshold``) or
  ``probabilities`` (``model_output: probabilities``; fluid where ``p > model_threshold``).
  An output of another size than the input is resized (bilinear) to the input's size
  before thresholding. A 2-channel output (background, fluid) is read as its channel 1.

The mask then goes through the same strip clean-up as the colour segmenter.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from visclab.formats.build_config import ProcessingConfig
from visclab.masks.blobs import keep_fluid_strip
from visclab.masks.errors import MaskError
from visclab.masks.segmenters.base import Segmenter

BATCH = 8


def to_model_input(images_bgr: Sequence[np.ndarray]) -> np.ndarray:
    """BGR uint8 images → float32 N × 3 × H × W RGB in [0, 1]."""
    batch = np.stack([np.asarray(image)[:, :, ::-1] for image in images_bgr])
    return np.ascontiguousarray(batch.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255)


class ModelSegmenter(Segmenter):
    def __init__(
        self,
        path: Path,
        kind: str,
        *,
        threshold: float = 0.5,
        output: str = "logits",
        piece_fraction: float = 0.02,
    ) -> None:
        self.path = Path(path)
        self.name = kind
        self.piece_fraction = piece_fraction
        if not self.path.is_file():
            raise MaskError(f"segmentation model {self.path} does not exist")
        if output == "logits":
            if not 0.0 < threshold < 1.0:
                raise MaskError(f"model_threshold {threshold} must be in (0, 1)")
            self._cut = math.log(threshold / (1.0 - threshold))
        else:
            self._cut = threshold
        self._fixed_batch = False
        if kind == "torchscript":
            self._run = self._torchscript()
        elif kind == "onnx":
            self._run = self._onnx()
        else:
            raise MaskError(f"unknown model segmenter {kind!r}: use torchscript or onnx")

    @classmethod
    def from_config(cls, config: ProcessingConfig) -> ModelSegmenter:
        return cls(
            Path(config.model_path or ""),
            config.segmenter,
            threshold=config.model_threshold,
            output=config.model_output,
            piece_fraction=config.color_piece_fraction,
        )

    def _torchscript(self):  # type: ignore[no-untyped-def]

        # Lazy: a TorchScript model only; colour-segmenting workers never load torch.
        import torch

        try:
            with (
                warnings.catch_warnings()
            ):  # TorchScript is deprecated, still the format users have
                warnings.simplefilter("ignore", DeprecationWarning)
                module = torch.jit.load(str(self.path), map_location="cpu")
        except (RuntimeError, ValueError) as error:
            raise MaskError(
                f"{self.path} is not a TorchScript model ({error}); export it with "
                "torch.jit.script / torch.jit.trace and torch.jit.save"
            ) from error
        module.eval()

        def run(batch: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                result = module(torch.from_numpy(batch))
            if isinstance(result, (tuple, list)):
                result = result[0]
            if isinstance(result, dict):
                result = next(iter(result.values()))
            return result.detach().float().cpu().numpy()

        return run

    def _onnx(self):  # type: ignore[no-untyped-def]
        # Lazy: an ONNX model only.
        import onnxruntime

        try:
            session = onnxruntime.InferenceSession(
                str(self.path), providers=["CPUExecutionProvider"]
            )
        except Exception as error:  # onnxruntime raises its own untyped errors
            raise MaskError(f"{self.path} is not a loadable ONNX model ({error})") from error
        first = session.get_inputs()[0]
        self._fixed_batch = isinstance(first.shape[0], int) and first.shape[0] == 1

        def run(batch: np.ndarray) -> np.ndarray:
            if self._fixed_batch and batch.shape[0] > 1:
                return np.concatenate([run(batch[i : i + 1]) for i in range(batch.shape[0])])
            return np.asarray(session.run(None, {first.name: batch})[0], dtype=np.float32)

        return run

    def _masks(self, scores: np.ndarray, size: tuple[int, int]) -> list[np.ndarray]:
        if scores.ndim == 4:
            scores = scores[:, 1] if scores.shape[1] == 2 else scores[:, 0]
        if scores.ndim != 3:
            raise MaskError(
                f"{self.path}: output shape {scores.shape}; the contract is N × 1 × H × W"
            )
        height, width = size
        masks = []
        for score in scores:
            if score.shape != (height, width):
                score = cv2.resize(score, (width, height), interpolation=cv2.INTER_LINEAR)
            masks.append(
                keep_fluid_strip((score > self._cut).astype(np.uint8), self.piece_fraction)
            )
        return masks

    def segment_many(self, images_bgr: Sequence[np.ndarray]) -> np.ndarray:
        out: list[np.ndarray] = []
        for start in range(0, len(images_bgr), BATCH):
            chunk = images_bgr[start : start + BATCH]
            scores = self._run(to_model_input(chunk))
            if scores.shape[0] != len(chunk):
                raise MaskError(
                    f"{self.path}: {scores.shape[0]} outputs for {len(chunk)} input images"
                )
            out.extend(self._masks(scores, chunk[0].shape[:2]))
        return np.stack(out)

    def segment(self, image_bgr: np.ndarray) -> np.ndarray:
        return self.segment_many([image_bgr])[0]

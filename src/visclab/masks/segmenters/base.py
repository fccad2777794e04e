"""The segmenter interface."""

from __future__ import annotations

import abc
from collections.abc import Sequence

import numpy as np


class Segmenter(abc.ABC):
    """Turns one camera image into a binary fluid mask of the same size."""

    name: str = "segmenter"

    @abc.abstractmethod
    def segment(self, image_bgr: np.ndarray) -> np.ndarray:
        """(H, W, 3) BGR uint8 → (H, W) uint8 0/1 (1 = fluid)."""

    def segment_many(self, images_bgr: Sequence[np.ndarray]) -> np.ndarray:
        """Several images → (N, H, W) uint8 0/1 (models override this to batch)."""
        return np.stack([self.segment(image) for image in images_bgr])

"""Segmenters: camera image (BGR uint8) → fluid mask (uint8 0/1), behind one interface.

* ``color`` (default, :mod:`.color`): dyed fluid on a white background.
* ``torchscript`` / ``onnx`` (:mod:`.model`): a user's network; the I/O contract is in
  :class:`visclab.masks.segmenters.model.ModelSegmenter`.

:func:`make_segmenter` builds the one a :class:`ProcessingConfig` names.
"""

from __future__ import annotations

from visclab.formats.build_config import ProcessingConfig
from visclab.masks.segmenters.base import Segmenter


def make_segmenter(config: ProcessingConfig) -> Segmenter:
    if config.segmenter == "color":
        # Lazy: only the segmenter asked for is loaded (a model one brings torch or onnxruntime).
        from visclab.masks.segmenters.color import ColorSegmenter

        return ColorSegmenter(piece_fraction=config.color_piece_fraction)
    # Lazy: only the segmenter asked for is loaded (a model one brings torch or onnxruntime).
    from visclab.masks.segmenters.model import ModelSegmenter

    return ModelSegmenter.from_config(config)


__all__ = ["Segmenter", "make_segmenter"]

"""One camera's episodes, one after another, in H.264 mp4 files on the nominal grid.

Frame ``n`` of a file has the presentation time ``n / fps`` exactly (stream time base
``1 / fps``, no B-frames), so an episode starting at file frame ``n0`` runs from
``n0 / fps`` to ``(n0 + length) / fps``: the ``from_timestamp`` / ``to_timestamp`` of
the episode table. Each episode begins with a keyframe, so a reader can cut an episode
out of the file without decoding (or, as Rerun does otherwise, re-encoding) the one
before it. A file takes the next episode while it is smaller than
:data:`~visclab.export.lerobot_format.VIDEO_FILES_SIZE_IN_MB`.
"""

from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

from visclab.export import lerobot_format as fmt


class CameraVideoWriter:
    """Writes ``videos/<key>/chunk-*/file-*.mp4`` under ``root``."""

    def __init__(self, root: Path, key: str, fps: int) -> None:
        self.root, self.key, self.fps = root, key, fps
        self.chunk_index, self.file_index = 0, 0
        self._container: Any = None
        self._stream: Any = None
        self._frames_in_file = 0
        self.first_file: Path | None = None

    def _path(self) -> Path:
        relative = fmt.VIDEO_PATH.format(
            video_key=self.key, chunk_index=self.chunk_index, file_index=self.file_index
        )
        return self.root / relative

    def _open(self, width: int, height: int) -> None:
        path = self._path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(path), "w")
        stream = self._container.add_stream(
            fmt.VIDEO_CODEC, rate=self.fps, options=dict(fmt.VIDEO_OPTIONS)
        )
        stream.width, stream.height, stream.pix_fmt = width, height, fmt.PIX_FMT
        stream.time_base = Fraction(1, self.fps)
        self._stream = stream
        self._frames_in_file = 0
        if self.first_file is None:
            self.first_file = path

    def _close(self) -> None:
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = self._stream = None

    def add_episode(self, images: Iterable[np.ndarray]) -> dict[str, float | int]:
        """Append one episode's RGB frames; its ``videos/<key>/…`` episode columns."""
        if self._container is not None:
            size_mb = self._path().stat().st_size / (1024 * 1024)
            if size_mb >= fmt.VIDEO_FILES_SIZE_IN_MB:
                self._close()
                self.chunk_index, self.file_index = next_file(self.chunk_index, self.file_index)
        start = self._frames_in_file if self._container is not None else 0
        count = 0
        for image in images:
            if self._container is None:
                self._open(image.shape[1], image.shape[0])
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            if count == 0:  # each episode starts on a keyframe (IDR): decodable on its own
                frame.pict_type = av.video.frame.PictureType.I
            frame.pts = self._frames_in_file
            frame.time_base = Fraction(1, self.fps)
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
            self._frames_in_file += 1
            count += 1
        prefix = f"videos/{self.key}/"
        return {
            prefix + "chunk_index": self.chunk_index,
            prefix + "file_index": self.file_index,
            prefix + "from_timestamp": start / self.fps,
            prefix + "to_timestamp": (start + count) / self.fps,
        }

    def close(self) -> None:
        self._close()


def next_file(chunk_index: int, file_index: int) -> tuple[int, int]:
    """The file after ``(chunk, file)``: a chunk holds :data:`CHUNKS_SIZE` files."""
    if file_index == fmt.CHUNKS_SIZE - 1:
        return chunk_index + 1, 0
    return chunk_index, file_index + 1


def video_info(path: Path, fps: int) -> dict[str, Any]:
    """The ``info`` of a video feature, read back from its first file as LeRobot does."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": fps,
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }

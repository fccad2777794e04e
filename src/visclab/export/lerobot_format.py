"""The facts of LeRobotDataset v3.0 that the writer follows, in one place.

Taken from LeRobot's own sources and documentation (``lerobot.datasets.utils`` and
``lerobot_dataset``, codebase version ``v3.0``, as in lerobot 0.4.x), and from what
Rerun's LeRobot importer reads; ``docs/export.md`` lists them with visclab's mapping.
"""

from __future__ import annotations

import json
from typing import Any

import pyarrow as pa

from visclab.formats.log_schema import ARM_JOINT_NAMES

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
"""Files per chunk folder (LeRobot's default)."""
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
"""A data or video file takes the next episode while it is smaller than this."""

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"

TASK_INDEX_COLUMN = "__index_level_0__"
"""tasks.parquet is a pandas frame indexed by the task string: pandas stores that index
as this column (and says so in the ``pandas`` schema metadata); LeRobot reads it with
``pandas.read_parquet`` and Rerun reads this column by name."""

VIDEO_CODEC = "libx264"
VIDEO_OPTIONS = {
    "g": "2",
    "crf": "23",
    "bf": "0",
    "preset": "fast",
    "forced-idr": "1",
}
"""H.264, a keyframe every 2 frames (LeRobot's default GOP, for random access while
training), no B-frames (decode order = presentation order: Rerun's video streams need
it), constant quality; a frame marked as an I-frame (each episode's first) is an IDR."""
PIX_FMT = "yuv420p"

CAMERA_KEY = "observation.images.camera"
"""The log's one camera (``/camera/color``)."""
STATE_KEY = "observation.state"
CAPTURE_TIME_KEY = "observation.camera_time_s"
CAMERA_INDEX_KEY = "observation.camera_frame_index"

STATE_NAMES = (
    *(f"{joint}.pos_rad" for joint in ARM_JOINT_NAMES),
    "tcp.x_m",
    "tcp.y_m",
    "tcp.z_m",
    "tcp.qx",
    "tcp.qy",
    "tcp.qz",
    "tcp.qw",
    "gripper.width_m",
    "wrench.fx_n",
    "wrench.fy_n",
    "wrench.fz_n",
    "wrench.tx_nm",
    "wrench.ty_nm",
    "wrench.tz_nm",
)

LABEL_FEATURES: dict[str, dict[str, Any]] = {
    "label.fluid_class": {"dtype": "string", "shape": [1], "names": None},
    "label.viscosity_cp": {"dtype": "float32", "shape": [1], "names": None},
    "label.log10_viscosity_cp": {"dtype": "float32", "shape": [1], "names": None},
    "label.temperature_c": {"dtype": "float32", "shape": [1], "names": None},
    "label.source": {"dtype": "string", "shape": [1], "names": None},
    "qa.verdict": {"dtype": "string", "shape": [1], "names": None},
}
"""Per-frame copies of the episode's labels (the same value on every frame)."""

INDEX_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""The columns every LeRobot dataset has (``DEFAULT_FEATURES``)."""

_ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64()}


def arrow_type(feature: dict[str, Any]) -> pa.DataType:
    """The parquet column type of a non-video feature, as Hugging Face ``datasets`` maps
    it: shape ``[1]`` a scalar, ``[n]`` a fixed-size list (``Sequence(length=n)``)."""
    dtype = feature["dtype"]
    scalar = pa.string() if dtype == "string" else _ARROW[dtype]
    shape = list(feature["shape"])
    if shape == [1]:
        return scalar
    if len(shape) == 1:
        return pa.list_(scalar, shape[0])
    raise ValueError(f"unsupported feature shape {shape}")


def data_schema(features: dict[str, dict[str, Any]]) -> pa.Schema:
    """The schema of every ``data/`` file: each non-video feature in info.json's order,
    with the ``huggingface`` metadata ``datasets`` writes (its features, so a reader that
    is given none gets the same types)."""
    fields = [
        pa.field(key, arrow_type(ft)) for key, ft in features.items() if ft["dtype"] != "video"
    ]
    table = {k: _hf_feature(v) for k, v in features.items() if v["dtype"] != "video"}
    hf = {"info": {"features": table}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(hf)})


def _hf_feature(feature: dict[str, Any]) -> dict[str, Any]:
    value = {"dtype": feature["dtype"], "_type": "Value"}
    if list(feature["shape"]) == [1]:
        return value
    return {"feature": value, "length": feature["shape"][0], "_type": "Sequence"}


def tasks_table(tasks: list[str]) -> pa.Table:
    """``meta/tasks.parquet``: ``task_index`` and the task string as the pandas index."""
    pandas_meta = {
        "index_columns": [TASK_INDEX_COLUMN],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": TASK_INDEX_COLUMN,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "visclab"},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema(
        [pa.field("task_index", pa.int64()), pa.field(TASK_INDEX_COLUMN, pa.string())],
        metadata={"pandas": json.dumps(pandas_meta)},
    )
    return pa.table(
        {"task_index": list(range(len(tasks))), TASK_INDEX_COLUMN: list(tasks)}, schema=schema
    )

"""A protocol's ``cameras:`` list (issue 41 item 4): names, backends, the old ``camera:``.

Whatever camera list a protocol holds, loading it gives a protocol whose cameras have
unique names safe as topic segments (and every further camera a backend), or one
``FormatError`` with a bounded message naming what is wrong.
"""

from __future__ import annotations

import copy

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from visclab.collection.backends import Station
from visclab.collection.errors import CollectionError
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import camera_topics
from visclab.formats.protocol import (
    CAMERA_NAME_PATTERN,
    RESERVED_CAMERA_NAMES,
    Protocol,
    load_protocol,
    parse_protocol,
)

from .conftest import SMOKE

BASE = yaml.safe_load(SMOKE.read_text())


def _with_cameras(cameras: object, *, keep_camera: bool = False) -> str:
    data = copy.deepcopy(BASE)
    if not keep_camera:
        del data["camera"]
    data["cameras"] = cameras
    return yaml.safe_dump(data, sort_keys=False)


def test_the_old_camera_mapping_is_one_camera_named_main() -> None:
    protocol = load_protocol(SMOKE)
    assert [c.name for c in protocol.cameras] == ["main"]
    assert protocol.camera is protocol.cameras[0] is protocol.primary_camera
    assert protocol.camera.backend is None and protocol.further_cameras == []
    assert protocol.camera.fps == 30 and protocol.camera.width_px == 1920
    assert protocol.yaml_text == SMOKE.read_text()  # the file, hence its sha256, unchanged


def test_a_camera_list_gives_the_primary_and_its_further_cameras() -> None:
    cameras = [
        {"name": "side", "fps": 30, "width_px": 320, "height_px": 240},
        {"name": "top", "backend": "sim:wide", "fps": 30, "width_px": 160, "height_px": 120},
    ]
    protocol = parse_protocol(_with_cameras(cameras))
    assert [c.name for c in protocol.cameras] == ["side", "top"]
    assert protocol.camera.name == "side" and protocol.camera.width_px == 320
    assert [c.backend for c in protocol.further_cameras] == ["sim:wide"]
    assert protocol.camera_named("top").height_px == 120
    with pytest.raises(FormatError, match=r"no camera 'front'.*side, top"):
        protocol.camera_named("front")
    # a protocol built in code writes the list back (not camera:), and that loads the same
    built = Protocol.model_validate(yaml.safe_load(_with_cameras(cameras)))
    assert "cameras" in yaml.safe_load(built.yaml_text)
    assert "camera" not in yaml.safe_load(built.yaml_text)
    assert parse_protocol(built.yaml_text).cameras == protocol.cameras


def test_the_stock_two_camera_protocol_loads() -> None:
    protocol = load_protocol(SMOKE.parent / "two-cameras.yaml")
    assert [(c.name, c.backend) for c in protocol.cameras] == [("side", None), ("wide", "sim:wide")]


@pytest.mark.parametrize(
    ("cameras", "expected"),
    [
        ([{"name": "a"}, {"name": "a", "backend": "sim:wide"}], "duplicate camera names"),
        ([{"name": "a"}, {"name": "b"}], r"cameras\[1\] \('b'\) has no backend"),
        ([{"name": "Side"}], "lower-case letters"),
        ([{"name": "a/b"}], "topic name"),
        ([{"name": ""}], "lower-case letters"),
        ([{"name": "color"}], "own topic names"),
        ([{"name": "a"}, {"name": "b", "backend": "usb:3"}], "not a camera backend"),
        ([{"name": "a"}, {"name": "b", "backend": "sim:top"}], "views are side, wide"),
        ([{"name": "a"}, {"name": "b", "backend": "opencv:"}], "needs a source"),
        ([], "at least 1"),
        ([{"name": "a"}, {"name": "b", "backend": "sim:wide", "fps": 10}], "camera 'b'"),
    ],
)
def test_a_bad_camera_list_is_one_clear_message(cameras: list, expected: str) -> None:
    with pytest.raises(FormatError, match=expected):
        parse_protocol(_with_cameras(cameras))


def test_camera_and_cameras_together_are_refused() -> None:
    with pytest.raises(FormatError, match="camera and cameras are both given"):
        parse_protocol(_with_cameras([{"name": "a"}], keep_camera=True))


def test_each_camera_has_its_own_topics_and_the_primary_keeps_the_old_ones() -> None:
    primary, further = camera_topics("side", primary=True), camera_topics("top", primary=False)
    assert (primary.color, primary.calibration, primary.timing, primary.frame) == (
        "/camera/color",
        "/camera/calibration",
        "/camera/timing",
        "camera",
    )
    assert (further.color, further.calibration, further.timing, further.frame) == (
        "/camera/top/color",
        "/camera/top/calibration",
        "/camera/top/timing",
        "camera_top",
    )


def _two(backend: str | None = None) -> object:
    first = {"name": "side", "width_px": 320, "height_px": 240}
    if backend is not None:
        first["backend"] = backend
    wide = {"name": "wide", "backend": "sim:wide", "width_px": 160, "height_px": 120}
    return parse_protocol(_with_cameras([first, wide]))


def test_camera_option_overrides_the_first_cameras_backend() -> None:
    protocol = _two(backend="opencv:0")
    with pytest.raises(CollectionError, match="must be --camera sim"):  # its own: opencv
        Station(protocol, camera=None)
    station = Station(protocol, camera="sim")  # --camera wins
    assert station.camera_name == "sim"
    assert station.camera_backends == {"side": "sim", "wide": "sim:wide"}
    # --resolution scales every camera alike
    assert Station(protocol, camera="sim", resolution=(160, 120)).camera_resolutions == {
        "side": (160, 120),
        "wide": (80, 60),
    }


def test_a_further_simulated_camera_needs_the_simulated_primary() -> None:
    with pytest.raises(CollectionError, match="primary camera must be --camera sim"):
        Station(_two(), camera="opencv:0")
    with pytest.raises(CollectionError, match="primary simulated camera is the side view"):
        Station(_two(), camera="sim:wide")


names = st.one_of(
    st.from_regex(CAMERA_NAME_PATTERN, fullmatch=True),
    st.sampled_from(sorted(RESERVED_CAMERA_NAMES)),
    st.text(max_size=40),
    st.integers(),
    st.none(),
)
backends = st.one_of(
    st.none(),
    st.sampled_from(["sim", "sim:wide", "sim:side", "opencv:0", "realsense", "realsense:123"]),
    st.text(max_size=30),
    st.integers(),
)
entries = st.one_of(
    st.fixed_dictionaries({}, optional={"name": names, "backend": backends}),
    st.integers(),
    st.text(max_size=10),
    st.none(),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cameras=st.one_of(st.lists(entries, max_size=10), entries))
def test_any_camera_list_is_valid_cameras_or_one_format_error(cameras: object) -> None:
    try:
        protocol = parse_protocol(_with_cameras(cameras))
    except FormatError as error:
        assert len(str(error)) < 5000
        return
    loaded = protocol.cameras
    assert loaded is not None and 1 <= len(loaded) <= 8
    if cameras is None:  # cameras: null is no list at all: the one default camera
        assert [c.name for c in loaded] == ["main"]
        return
    assert isinstance(cameras, list) and len(cameras) == len(loaded)
    names_seen = [c.name for c in loaded]
    assert len(set(names_seen)) == len(names_seen)
    for camera in loaded:
        assert CAMERA_NAME_PATTERN.fullmatch(camera.name)
        assert camera.name not in RESERVED_CAMERA_NAMES
    assert all(c.backend is not None for c in loaded[1:])
    assert protocol.camera == loaded[0]
    # what was given is what was loaded
    for given_entry, camera in zip(cameras, loaded, strict=True):
        assert camera.name == given_entry.get("name", "main")
        assert camera.backend == given_entry.get("backend")

"""Segmenters on simulated-lab images (IoU against the sim's truth) and user models."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from onnx import TensorProto, helper

from visclab.fluids import FLUID_CLASSES
from visclab.formats.errors import FormatError
from visclab.masks.blobs import keep_fluid_strip
from visclab.masks.errors import MaskError
from visclab.masks.segmenters import make_segmenter
from visclab.masks.segmenters.color import ColorSegmenter
from visclab.masks.segmenters.model import ModelSegmenter
from visclab.processing import ProcessingConfig
from visclab.sim.config import SimConfig
from visclab.sim.lab import SimLab


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return float((a & b).sum() / max((a | b).sum(), 1))


def _sim_frames(fluid: str, width: int, height: int, seed: int, n: int, reduce: int = 1):
    """(JPEG-decoded image, true mask) pairs while the fluid sloshes after a push."""
    spec = FLUID_CLASSES[fluid]
    lab = SimLab(
        SimConfig(
            width_px=width,
            height_px=height,
            seed=seed,
            repetition=1,
            viscosity_cp=float(np.mean(spec.viscosity_range_cp)),
            dye_bgr=spec.dye_bgr,
            start_time_ns=0,
        )
    )
    lab.command_gripper(0.0, 60.0, grasp=True)
    lab.advance_to(int(0.8e9))
    lab.command_linear_move((0.3, 0.0, 0.0), 1.0)
    pairs = []
    for i in range(n):
        lab.advance_to(int(1.2e9 + i * 0.15e9))  # during and after the push
        ok, jpeg = cv2.imencode(".jpg", lab.render(), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        flag = {1: cv2.IMREAD_COLOR, 4: cv2.IMREAD_REDUCED_COLOR_4}[reduce]
        image = cv2.imdecode(jpeg, flag)
        truth = lab.true_fluid_mask().astype(np.uint8) * 255
        if reduce > 1:  # the truth at the decoded size: area fraction ≥ 0.5
            truth = cv2.resize(truth, image.shape[1::-1], interpolation=cv2.INTER_AREA)
        pairs.append((image, truth > 127))
    return pairs


@pytest.mark.parametrize(
    ("fluid", "width", "height", "reduce"),
    [(fluid, 640, 480, 1) for fluid in sorted(FLUID_CLASSES)] + [("coffee", 1920, 1440, 4)],
)
def test_color_segmenter_matches_sim_truth(fluid: str, width: int, height: int, reduce: int):
    """Mean IoU ≥ 0.95 at the size the build segments (≈ 480–640 px wide)."""
    segmenter = make_segmenter(ProcessingConfig())
    pairs = _sim_frames(fluid, width, height, seed=7, n=12, reduce=reduce)
    ious = [_iou(segmenter.segment(image), truth) for image, truth in pairs]
    assert np.mean(ious) >= 0.95, ious


def test_color_segmenter_ignores_gripper_and_empty_scene() -> None:
    image = np.full((120, 200, 3), 240, np.uint8)
    image[20:90, 90:110] = 45  # dark grey fingers
    segmenter = make_segmenter(ProcessingConfig())
    assert segmenter.segment(image).sum() == 0
    image[70:85, 40:160] = (200, 90, 40)  # a blue strip of dyed fluid behind the fingers
    image[70:85, 90:110] = 45
    mask = segmenter.segment(image)
    expected = np.zeros((120, 200), np.uint8)
    expected[70:85, 40:160] = 1
    expected[70:85, 90:110] = 0
    assert _iou(mask, expected) > 0.97


class BlueNet(torch.nn.Module):
    """A tiny 'network' that needs RGB in [0, 1]: logit = 40 · (blue − red − 0.2)."""

    def __init__(self, half: bool = False) -> None:
        super().__init__()
        self.half = half

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.half:
            x = torch.nn.functional.avg_pool2d(x, 2)
        return 40.0 * (x[:, 2:3] - x[:, 0:1] - 0.2)


def _onnx_blue(path: Path, probabilities: bool) -> None:
    """The same in ONNX, with an N × H × W output (the contract accepts it)."""
    nodes = [
        helper.make_node("Gather", ["x", "blue"], ["b"], axis=1),
        helper.make_node("Gather", ["x", "red"], ["r"], axis=1),
        helper.make_node("Sub", ["b", "r"], ["d"]),
        helper.make_node("Sub", ["d", "offset"], ["centred"]),
        helper.make_node("Mul", ["centred", "gain"], ["logit" if probabilities else "y"]),
    ]
    if probabilities:
        nodes.append(helper.make_node("Sigmoid", ["logit"], ["y"]))
    graph = helper.make_graph(
        nodes,
        "blue",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, "H", "W"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", "H", "W"])],
        initializer=[
            helper.make_tensor("blue", TensorProto.INT64, [], [2]),
            helper.make_tensor("red", TensorProto.INT64, [], [0]),
            helper.make_tensor("offset", TensorProto.FLOAT, [], [0.2]),
            helper.make_tensor("gain", TensorProto.FLOAT, [], [40.0]),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def _expected(image_bgr: np.ndarray) -> np.ndarray:
    image = image_bgr.astype(np.float32) / 255
    return (image[:, :, 0] - image[:, :, 2] > 0.2).astype(np.uint8)


@pytest.fixture(scope="module")
def sim_pairs():
    return _sim_frames("water", 320, 240, seed=3, n=4)


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_torchscript_segmenter_follows_the_contract(tmp_path: Path, sim_pairs) -> None:
    path = tmp_path / "net.pt"
    torch.jit.save(torch.jit.script(BlueNet()), str(path))
    config = ProcessingConfig(segmenter="torchscript", model_path=str(path))
    segmenter = make_segmenter(config)
    images = [image for image, _ in sim_pairs]
    masks = segmenter.segment_many(images)
    assert masks.shape == (4, 240, 320) and masks.dtype == np.uint8
    for mask, (image, truth) in zip(masks, sim_pairs, strict=True):
        expected = _expected(image)
        assert expected.sum() > 1000  # the water is blue: BGR fed as RGB would find nothing
        assert _iou(mask, expected) > 0.98  # the model's own output (after strip clean-up)
        assert _iou(mask, truth) > 0.8

    half = tmp_path / "half.pt"
    torch.jit.save(torch.jit.script(BlueNet(half=True)), str(half))
    small = make_segmenter(config.model_copy(update={"model_path": str(half)}))
    resized = small.segment(images[0])
    assert resized.shape == (240, 320) and _iou(resized, masks[0]) > 0.9


@pytest.mark.parametrize("probabilities", [False, True])
def test_onnx_segmenter_follows_the_contract(tmp_path: Path, sim_pairs, probabilities) -> None:
    path = tmp_path / "net.onnx"
    _onnx_blue(path, probabilities)
    config = ProcessingConfig(
        segmenter="onnx",
        model_path=str(path),
        model_output="probabilities" if probabilities else "logits",
    )
    segmenter = make_segmenter(config)
    masks = segmenter.segment_many([image for image, _ in sim_pairs])
    for mask, (image, _) in zip(masks, sim_pairs, strict=True):
        assert _iou(mask, _expected(image)) > 0.98


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_bad_model_files_are_reported(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(MaskError, match="not a TorchScript model"):
        ModelSegmenter(junk, "torchscript")
    with pytest.raises(MaskError, match="not a loadable ONNX model"):
        ModelSegmenter(junk, "onnx")
    with pytest.raises(MaskError, match="does not exist"):
        ModelSegmenter(tmp_path / "missing.onnx", "onnx")
    with pytest.raises(FormatError, match="needs model_path"):
        from visclab.formats.build_config import parse_config

        parse_config({"segmenter": "onnx"})


def _load_definitions():
    """``segmenter_definitions.py`` beside this file (tests are imported by path)."""
    path = Path(__file__).with_name("segmenter_definitions.py")
    spec = importlib.util.spec_from_file_location("segmenter_definitions", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_DEFINITIONS = _load_definitions()


@st.composite
def _chroma_planes(draw) -> np.ndarray:
    """Chroma planes from flat ones to a noisy background with a bright strip."""
    height, width = draw(st.integers(1, 40)), draw(st.integers(1, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    plane = rng.integers(0, draw(st.integers(1, 256)), (height, width)).astype(np.uint8)
    if draw(st.booleans()):
        y0, x0 = draw(st.integers(0, height - 1)), draw(st.integers(0, width - 1))
        plane[y0 : y0 + draw(st.integers(1, 12)), x0 : x0 + draw(st.integers(1, 30))] = draw(
            st.integers(0, 255)
        )
    return plane


@settings(max_examples=300, deadline=None)
@given(_chroma_planes())
def test_the_histogram_threshold_is_the_threshold_by_definition(plane: np.ndarray) -> None:
    segmenter = ColorSegmenter()
    assert segmenter.threshold(plane) == _DEFINITIONS.threshold_by_definition(segmenter, plane)


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 50),
    st.integers(1, 70),
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 0.6),
    st.sampled_from([0.05, 0.2, 0.5]),
)
def test_the_strip_labelled_in_its_bounding_box_is_the_strip_of_the_whole_frame(
    height: int, width: int, seed: int, density: float, piece_fraction: float
) -> None:
    """Random specks and blocks, touching the borders or not: the same mask as labelling
    every pixel of the frame (values other than 0/1 count as fluid)."""
    rng = np.random.default_rng(seed)
    mask = (rng.random((height, width)) < density * 0.3).astype(np.uint8) * rng.integers(1, 255)
    for _ in range(rng.integers(0, 4)):
        y0, x0 = rng.integers(0, height), rng.integers(0, width)
        mask[y0 : y0 + rng.integers(1, 15), x0 : x0 + rng.integers(1, 40)] = 1
    expected = _DEFINITIONS.strip_by_definition(mask, piece_fraction)
    kept = keep_fluid_strip(mask, piece_fraction)
    assert kept.dtype == np.uint8
    np.testing.assert_array_equal(kept, expected)

"""Protocol validation against hostile input: numbers, names, YAML bombs, arbitrary trees.

Whatever the YAML holds, loading it gives a valid protocol or one ``VisclabError`` with a
bounded message, never another exception (issue 12, defects 4, 5 and the alias bomb).
"""

from __future__ import annotations

import copy
import math

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from visclab.collection import CollectionError, Protocol, parse_protocol
from visclab.errors import VisclabError
from visclab.formats.errors import FormatError

from .conftest import SMOKE

BASE = yaml.safe_load(SMOKE.read_text())


def _with(path: str, value: object) -> str:
    data = copy.deepcopy(BASE)
    *parents, last = path.split(".")
    target = data
    for key in parents:
        target = target[key]
    target[last] = value
    return yaml.safe_dump(data, sort_keys=False)


@pytest.mark.parametrize(
    "field",
    [
        "motion.settle_s",
        "motion.pre_roll_s",
        "motion.grasp_timeout_s",
        "motion.push_end_timeout_s",
        "motion.push_duration_s",
        "motion.return_duration_s",
        "camera.max_frame_gap_s",
    ],
)
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, 1e7])
def test_every_duration_is_finite_and_bounded(field: str, value: float) -> None:
    with pytest.raises(FormatError, match=field.split(".")[-1]):
        parse_protocol(_with(field, value))


@pytest.mark.parametrize("field", ["motion.push_displacement_m", "motion.start_position_m"])
@given(coordinate=st.floats(min_value=2.0, exclude_min=True, allow_infinity=False))
@settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_position_beyond_any_reach_is_one_short_message(field: str, coordinate: float) -> None:
    """1e308 m used to print its 300 digits in every safety check it failed."""
    with pytest.raises(FormatError, match=field.split(".")[-1]) as error:
        parse_protocol(_with(field, [coordinate, 0.0, 0.0]))
    assert len(str(error.value)) < 300


@pytest.mark.parametrize("seed", [-1, True, False, 2**40, 1.5, "7"])
def test_seed_is_a_non_negative_int_not_a_bool(seed: object) -> None:
    with pytest.raises(FormatError, match="seed"):
        parse_protocol(_with("seed", seed))


def test_nan_workspace_is_refused_naming_the_field() -> None:
    with pytest.raises(FormatError, match=r"motion\.workspace\.x_m") as caught:
        parse_protocol(_with("motion.workspace", {"x_m": [math.nan, math.nan]}))
    assert "nan, nan]" not in str(caught.value).split("workspace.x_m")[0]


@pytest.mark.parametrize("name", ["water\n", "water\r", "\nwater", "wa\nter", "water "])
def test_names_must_match_as_a_whole(name: str) -> None:
    with pytest.raises(FormatError, match="sample name"):
        parse_protocol(_with("samples", [{"name": name, "fluid": "water"}]))
    with pytest.raises(FormatError, match="protocol name"):
        parse_protocol(_with("name", name))


def test_yaml_alias_bomb_gives_a_short_message() -> None:
    bomb = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for level in "bcdefghi":
        previous = chr(ord(level) - 1)
        bomb.append(f"{level}: &{level} [" + ", ".join([f"*{previous}"] * 9) + "]")
    text = "\n".join(bomb) + "\nname: *i\nsamples: *i\ndescription: *i\nmotion: *i\n"
    with pytest.raises(FormatError) as caught:
        parse_protocol(text)
    assert len(str(caught.value)) < 5000


scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20)
)
trees = st.recursive(
    scalars,
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(st.text(max_size=12) | st.integers(), children, max_size=4)
    ),
    max_leaves=20,
)
fields = st.sampled_from(
    [
        "name",
        "seed",
        "repetitions",
        "order",
        "description",
        "samples",
        "motion.start_position_m",
        "motion.workspace",
        "motion.grasp_force_n",
        "motion.push_displacement_m",
        "motion.push_duration_s",
        "motion.settle_s",
        "camera.fps",
        "camera.width_px",
        "camera.intrinsics",
        "camera.exposure_value",
        "motion",
        "camera",
    ]
)


def _outcome(text: str) -> None:
    try:
        protocol = parse_protocol(text)
    except VisclabError as error:
        assert len(str(error)) < 5000
        return
    assert isinstance(protocol, Protocol)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(field=fields, value=trees)
@example(field="motion.push_displacement_m", value=[0.0, 0.0, 1.3407807929942597e154])
def test_any_value_in_any_field_is_a_protocol_or_a_visclab_error(field: str, value: object) -> None:
    _outcome(_with(field, value))


@settings(max_examples=200, deadline=None)
@given(tree=trees)
def test_any_yaml_document_is_a_protocol_or_a_visclab_error(tree: object) -> None:
    _outcome(yaml.safe_dump(tree))


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_any_text_is_a_protocol_or_a_visclab_error(text: str) -> None:
    _outcome(text)


@given(st.text(alphabet=", \t", max_size=12))
def test_an_only_that_names_no_sample_is_refused(text: str) -> None:
    from visclab.collection.commands import parse_only
    from visclab.collection.plan import plan_episodes

    with pytest.raises(CollectionError, match="--only names no sample"):
        plan_episodes(parse_protocol(SMOKE.read_text()), only=parse_only(text))

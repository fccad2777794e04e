"""Protocol loading and safety validation: every rule names the field, value and limit."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from visclab import fluids
from visclab.collection import CollectionError, load_protocol
from visclab.collection.labels import sample_label
from visclab.collection.plan import episode_seed, plan_episodes
from visclab.formats.errors import FormatError

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _smoke_with(tmp_path: Path, section: str | None, **changes: object) -> Path:
    data = yaml.safe_load(SMOKE.read_text())
    target = data if section is None else data[section]
    target.update(changes)
    return _write(tmp_path, data)


def test_shipped_protocols_load_with_paper_sets() -> None:
    smoke = load_protocol(SMOKE)
    assert len(plan_episodes(smoke)) == 4
    classification = load_protocol(REPO / "protocols" / "classification-5-fluids.yaml")
    assert sorted(s.fluid for s in classification.samples) == sorted(fluids.FLUID_CLASSES)
    assert len(plan_episodes(classification)) == 150
    regression = load_protocol(REPO / "protocols" / "regression-glycerol-8.yaml")
    percents = [s.concentration_percent for s in regression.samples]
    assert percents == [0, 20, 30, 40, 50, 60, 70, 90]
    assert {s.basis for s in regression.samples} == {"wt"}
    labels = [sample_label(s, regression.seed).viscosity_cp for s in regression.samples]
    paper = [fluids.PAPER_GLYCEROL_LABELS_CP[float(p)] for p in percents]
    assert labels == pytest.approx(paper, rel=0.05)
    assert 220 <= len(plan_episodes(regression)) <= 240


def test_protocol_hash_is_of_the_file_text(tmp_path: Path) -> None:
    copy = tmp_path / "smoke.yaml"
    copy.write_text(SMOKE.read_text() + "\n# a comment changes the hash\n")
    assert load_protocol(copy).sha256 != load_protocol(SMOKE).sha256
    assert load_protocol(SMOKE).yaml_text == SMOKE.read_text()


@pytest.mark.parametrize(
    ("section", "changes", "expected"),
    [
        ("motion", {"grasp_force_n": 80.0}, ["motion.grasp_force_n", "80.0 N", "70.0"]),
        ("motion", {"grasp_force_n": 0.0}, ["motion.grasp_force_n", "(0, 70.0]"]),
        (
            "motion",
            {"push_displacement_m": [0.60, 0.0, 0.0]},
            ["push end pose", "x = 0.910 m", "(-0.3, 0.64)", "flange frame", "front wall"],
        ),
        (
            "motion",
            {"start_position_m": [0.31, 0.6, 0.49]},
            ["motion.start_position_m", "y = 0.600 m", "(-0.36, 0.36)", "side +y wall"],
        ),
        (
            "motion",
            {"push_duration_s": 0.3},
            ["motion.push_duration_s", "peak speed 1.88 m/s", "1.7 m/s"],
        ),
        ("motion", {"settle_s": 3.0}, ["motion.settle_s = 3.0 s", "150 frames"]),
        ("motion", {"open_width_m": 0.1}, ["motion.open_width_m = 0.1 m", "[0, 0.08]"]),
        ("motion", {"push_lenght_m": 0.3}, ["motion.push_lenght_m", "unknown field"]),
        ("camera", {"jpeg_quality": 120}, ["camera.jpeg_quality = 120", "less than or equal"]),
    ],
)
def test_each_safety_and_schema_rule_names_field_value_and_limit(
    tmp_path: Path, section: str, changes: dict, expected: list[str]
) -> None:
    with pytest.raises(FormatError) as caught:
        load_protocol(_smoke_with(tmp_path, section, **changes))
    message = str(caught.value)
    for fragment in expected:
        assert fragment in message, message


def test_acceleration_limit_applies_even_when_speed_is_fine(tmp_path: Path) -> None:
    # 0.30 m in 0.36 s: peak speed 1.56 m/s (< 1.7) but 13.4 m/s² (> 13).
    with pytest.raises(FormatError, match=r"peak acceleration 13\.4 m/s²") as caught:
        load_protocol(_smoke_with(tmp_path, "motion", push_duration_s=0.36))
    assert "peak speed" not in str(caught.value)


def test_return_motion_is_checked_too(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match=r"motion\.return_duration_s"):
        load_protocol(_smoke_with(tmp_path, "motion", return_duration_s=0.2))
    load_protocol(_smoke_with(tmp_path, "motion", return_duration_s=0.2, return_to_start=False))


def test_all_violations_reported_at_once(tmp_path: Path) -> None:
    path = _smoke_with(tmp_path, "motion", grasp_force_n=100.0, push_duration_s=0.2)
    with pytest.raises(FormatError) as caught:
        load_protocol(path)
    assert "grasp_force_n" in str(caught.value)
    assert "push_duration_s" in str(caught.value)


def test_unknown_fluid_lists_known_ones(tmp_path: Path) -> None:
    data = yaml.safe_load(SMOKE.read_text())
    data["samples"][1] = {"name": "honey", "fluid": "honey"}
    with pytest.raises(FormatError) as caught:
        load_protocol(_write(tmp_path, data))
    message = str(caught.value)
    assert "samples[1]" in message
    assert "unknown fluid 'honey'" in message
    assert "dish_soap" in message and "glycerol" in message


def test_glycerol_needs_a_concentration(tmp_path: Path) -> None:
    data = yaml.safe_load(SMOKE.read_text())
    data["samples"] = [{"name": "g50", "fluid": "glycerol"}]
    with pytest.raises(FormatError, match="concentration_percent"):
        load_protocol(_write(tmp_path, data))


def test_duplicate_and_unsafe_sample_names(tmp_path: Path) -> None:
    data = yaml.safe_load(SMOKE.read_text())
    data["samples"] = [{"name": "water", "fluid": "water"}] * 2
    with pytest.raises(FormatError, match="duplicate sample names"):
        load_protocol(_write(tmp_path, data))
    data["samples"] = [{"name": "../evil", "fluid": "water"}]
    with pytest.raises(FormatError, match="file name"):
        load_protocol(_write(tmp_path, data))


def test_malformed_yaml_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: smoke\nmotion:\n  grasp_force_n: [60\nsamples: []\n")
    with pytest.raises(FormatError, match=r"not valid YAML at line \d+, column \d+"):
        load_protocol(path)
    path.write_text("- just\n- a list\n")
    with pytest.raises(FormatError, match="must be a YAML mapping"):
        load_protocol(path)


def test_missing_file_and_missing_fields(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="does not exist"):
        load_protocol(tmp_path / "nope.yaml")
    with pytest.raises(FormatError, match=r"samples: Field required"):
        load_protocol(_write(tmp_path, {"name": "x"}))


def test_plan_orders_subsets_and_seeds(tmp_path: Path) -> None:
    protocol = load_protocol(_smoke_with(tmp_path, None, order="interleaved", repetitions=3))
    plan = plan_episodes(protocol)
    assert [e.stem for e in plan[:3]] == ["water_000", "dish_soap_000", "water_001"]
    subset = plan_episodes(protocol, only=["dish_soap"], repetitions=2)
    assert [e.stem for e in subset] == ["dish_soap_000", "dish_soap_001"]
    with pytest.raises(CollectionError, match="--only names samples not in protocol"):
        plan_episodes(protocol, only=["coffee"])
    shuffled = load_protocol(_smoke_with(tmp_path, None, order="shuffled", repetitions=5))
    order = [e.stem for e in plan_episodes(shuffled)]
    assert sorted(order) == sorted(e.stem for e in plan_episodes(protocol, repetitions=5))
    assert order == [e.stem for e in plan_episodes(shuffled)]  # deterministic
    assert episode_seed(0, "water", 1) == episode_seed(0, "water", 1)
    assert len({episode_seed(0, "water", r) for r in range(10)}) == 10


def test_sample_label_is_fixed_per_bottle_and_measured_value_wins(tmp_path: Path) -> None:
    data = yaml.safe_load(SMOKE.read_text())
    data["samples"] = [
        {"name": "coffee_a", "fluid": "coffee"},
        {"name": "soap_measured", "fluid": "dish_soap", "viscosity_cp": 450.0},
    ]
    protocol = load_protocol(_write(tmp_path, data))
    coffee = sample_label(protocol.samples[0], protocol.seed)
    assert coffee == sample_label(protocol.samples[0], protocol.seed)
    assert 1.0 <= coffee.viscosity_cp <= 10.0
    soap = sample_label(protocol.samples[1], protocol.seed)
    assert soap.viscosity_cp == 450.0
    assert "measured" in soap.provenance

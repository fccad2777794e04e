"""The demo's report written from real, evaluated runs (every section, no stage re-run)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from rich.console import Console

from visclab.demo.plan import DemoPlan, DemoSizing
from visclab.demo.probe import MachineProbe, TrainingSpeed
from visclab.demo.report import write_report
from visclab.demo.stages import RealVideoResult, real_videos
from visclab.formats.range_verdict import RangeVerdict
from visclab.models import evaluate, train_clip_head
from visclab.models.prediction import predict_clip
from visclab.models.run import Run
from visclab.processing import DatasetStore


@pytest.mark.parametrize("clip_heads", [False, True])
def test_report_from_evaluated_runs(
    clip_heads: bool,
    class_run: Path,
    glycerol_run: Path,
    class_dataset: Path,
    glycerol_dataset: Path,
    tmp_path: Path,
) -> None:
    plan = DemoPlan(root=tmp_path, arch="paper", real_masks=tmp_path / "real")
    plan.run_root.mkdir(parents=True)
    reports = {}
    for task, run, dataset in (
        (plan.tasks[0], class_run, class_dataset),
        (plan.tasks[1], glycerol_run, glycerol_dataset),
    ):
        shutil.copytree(run, plan.run_dir(task))
        plan.datasets_dir.mkdir(exist_ok=True)
        plan.dataset_dir(task).symlink_to(dataset)
        if clip_heads:
            train_clip_head(plan.run_dir(task), device="cpu", num_threads=1)
        reports[task.name] = evaluate(plan.run_dir(task), device="cpu", window_stride=2)
    probe = MachineProbe(2, "cpu", (TrainingSpeed(2, True, 80.0),), 2.0, 1.0, 12.0)
    sizing = DemoSizing(
        {"classification": 10, "regression": 10},
        2.0,
        260.0,
        600.0,
        2,
        True,
        80.0,
        "given with --repetitions",
        reserve_s=84.0,
    )
    configs = {task.name: Run.open(plan.run_dir(task)).record for task in plan.tasks}
    # The real-video stage on a stored dataset in the real videos' place (the tiny runs
    # read 16 x 32 frames, not the mask videos' 40 x 100): both runs answer every video.
    plan.real_dataset_dir.symlink_to(class_dataset)
    staged = real_videos(plan, Console(quiet=True))
    stored = DatasetStore.open(class_dataset)
    assert staged is not None and [r.video for r in staged] == [v.id for v in stored.videos]
    valued = predict_clip(plan.run_dir(plan.tasks[1]), stored.video_frames(0), device="cpu")
    assert staged[0].label_cp == stored.videos[0].viscosity_cp
    assert staged[0].regressor_cp == pytest.approx(valued.viscosity_cp)
    assert (staged[0].clip_head_cp is not None) == clip_heads
    if clip_heads:
        assert staged[0].estimated_cp == pytest.approx(valued.clip_head_viscosity_cp)
        assert all((r.clip_head_predicted is not None) for r in staged)
    # Every answer the real-video stage gives carries its verdict, a known one where the
    # run holds its range (the clip heads' runs, trained here: both ranges).
    assert all(r.class_range is not None and r.value_range is not None for r in staged)
    if clip_heads:
        assert all(r.class_range.in_range is not None for r in staged)  # type: ignore[union-attr]
    far = RangeVerdict(False, 7.3, 2.1)
    real = [
        RealVideoResult(
            "oil_04_Masks", "oil", "water", 0.7, None, 25.5, 30.0, 12.0, far, RangeVerdict.unknown()
        )
    ]
    report = write_report(
        plan, probe, sizing, configs, reports, {"probe": 12.0}, 900.0, real, None
    ).read_text()
    for heading in (
        "## Targets (held-out simulated test videos)",
        "## Plan (sized by a probe",
        "## Model",
        "## Splits and model selection",
        "## Stage times",
        "## Sim to real",
        "## How far apart the simulated samples are",
        "## classification",
        "## regression",
    ):
        assert heading in report
    assert "| stretch: real mask videos named right | 1 of 1 | 0 of 1 | **missed** |" in report
    assert "training guaranteed 600 s, shared between the tasks; 84 s kept after it" in report
    assert (
        "| oil_04_Masks | oil | — | (water) | 70% | **no** (7.3 > 2.1) | 25.5 | 30? | 12? "
        "| unknown (no range stored; retrain) |"
    ) in report
    assert "Marked out of the training range: the classification run 1 of 1." in report
    assert (
        "| stretch: real mask videos named wrong, marked out of the training range | every one "
        "| 1 of 1 | met |"
    ) in report
    table = report.split("## Targets")[1].split("\n\n")[2]
    if clip_heads:
        # The clip head's rows are counted; the paper's heads are shown as references.
        assert "| video-level accuracy (clip head) | 100 % |" in table
        assert "| clip head: rank order (Spearman ρ) |" in table
        assert "| unfrozen (paper's head): rank order (Spearman ρ) |" in table
        references = [line for line in table.splitlines() if "| reference (" in line]
        assert any("majority vote" in line for line in references)
        assert all("clip head" not in line.split("|")[1] for line in references)
        counted = [line for line in table.splitlines()[2:] if "| reference (" not in line]
        stretch = [line for line in counted if "stretch:" in line]
        headline = report.split("## Targets")[1].split("\n\n")[1]
        met = sum(line.endswith("| met |") for line in counted if line not in stretch)
        assert headline.startswith(f"{met} of ")
        assert f" of {len(counted) - len(stretch)} targets met" in headline
        assert "## Clip head" in report
        clip = configs["classification"].evaluation.clip_head  # type: ignore[union-attr]
        assert clip is not None and len(clip.outcomes) == clip.videos
        assert "where their class's viscosity range meets another's" in report
    else:
        assert "unfrozen: rank order (Spearman ρ)" in table
        assert "reference (" not in table and "## Clip head" not in report
    assert "| water |" in report and "| glycerol_90 |" in report  # separability rows
    assert report.count("One-number reference") == 2  # one per task
    # The task reports' plots are linked from the top-level report's folder.
    assert "](classification/plots/" in report and "](regression/plots/" in report


def test_one_number_reference_reads_train_and_validation_videos_only(tmp_path: Path) -> None:
    import re

    from visclab.demo.report import early_reference_text
    from visclab.demo.separability import early_reference

    def one_number_reference(store, early):
        return early_reference_text(early_reference(store, early))

    from visclab.models.synthetic import write_synthetic_dataset
    from visclab.sim.calibration import surface_asymmetry

    for name, levels in (
        ("classes", {"water": ("water", 1.0), "soap": ("dish_soap", 600.0)}),
        ("levels", {f"g{cp:g}": ("glycerol", cp) for cp in (1.0, 6.0, 23.0, 224.0)}),
    ):
        store = write_synthetic_dataset(tmp_path / name, levels, 8)
        early = {i: surface_asymmetry(store.video_frames(i), 0).percent for i in range(len(store))}
        line = one_number_reference(store, early)
        # The test videos are not read: poisoning their values changes nothing.
        assert (
            one_number_reference(store, {**early, **dict.fromkeys(store.indices("test"), 1e9)})
            == line
        )
        if name == "classes":
            val = len(store.indices("val"))
            assert f"names {val} of {val} validation videos" in line  # far-apart fluids
        else:
            from scipy.stats import spearmanr

            rho = float(re.search(r"videos: (-?[0-9.]+)", line).group(1))
            seen = store.indices("train") + store.indices("val")
            expected = spearmanr(
                [store.videos[i].viscosity_cp for i in seen], [-early[i] for i in seen]
            ).statistic
            assert rho == pytest.approx(expected, abs=5e-4)
            assert rho > 0.5  # thicker synthetic fluids settle faster


def test_window_reference_reads_train_and_validation_windows_only(tmp_path: Path) -> None:
    import numpy as np

    from visclab.demo.report import window_reference_text
    from visclab.demo.separability import window_motion_percent
    from visclab.demo.separability import window_reference as measure

    def window_reference(store, motion):
        reference = measure(store, motion)
        return None if reference is None else (window_reference_text(reference), reference.accuracy)

    from visclab.models.synthetic import write_synthetic_dataset
    from visclab.sim.calibration import surface_asymmetry

    levels = {"water": ("water", 1.0), "soap": ("dish_soap", 600.0)}
    store = write_synthetic_dataset(tmp_path / "classes", levels, 8)
    window = store.config.window
    motion = {
        i: window_motion_percent(surface_asymmetry(store.video_frames(i), 0, 150), window)
        for i in range(len(store))
    }
    assert all(len(m) == 150 - window + 1 and (m >= 0).all() for m in motion.values())
    text, accuracy = window_reference(store, motion)
    poisoned = {**motion, **{i: np.full(139, 1e9) for i in store.indices("test")}}
    assert window_reference(store, poisoned) == (text, accuracy)
    windows = len(store.indices("val")) * (150 - window + 1)
    assert f"of {windows} validation windows (chance 50%)" in text
    assert accuracy > 0.8  # a still, thick fluid against a rocking thin one
    one_class = write_synthetic_dataset(tmp_path / "one", {"w": ("water", 1.0)}, 6)
    assert window_reference(one_class, {i: motion[0] for i in range(len(one_class))}) is None

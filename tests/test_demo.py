"""The demo's sizing, probe and targets (the whole demo is `make demo`, too long for CI)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visclab.demo.plan import (
    DATA_OVERRUN,
    DATA_SHARE,
    DEADLINE_MIN_REPETITIONS,
    MAX_REPETITIONS,
    MIN_EVALUATION_RESERVE_S,
    MIN_REPETITIONS,
    MIN_TRAINING_S,
    OVERRUN_ALLOWANCE_S,
    RESERVE_REFERENCE_S,
    RESERVE_REFERENCE_WINDOWS_PER_S,
    TASKS,
    DemoPlan,
    data_limit_s,
    evaluation_reserve_s,
    recording_time_s,
    size_plan,
)
from visclab.demo.probe import MachineProbe, TrainingSpeed, probe_machine
from visclab.demo.report import real_rank_rho, targets
from visclab.demo.stages import RealVideoResult
from visclab.formats.range_verdict import RangeVerdict
from visclab.models.architecture import named_architecture


def _probe(episode_s: float, speeds: tuple[TrainingSpeed, ...] | None = None) -> MachineProbe:
    return MachineProbe(
        cpu_count=2,
        device="cpu",
        training=speeds or (TrainingSpeed(1, True, 40.0), TrainingSpeed(2, True, 70.0)),
        record_episode_s=episode_s,
        build_episode_s=episode_s,
        probe_s=10.0,
    )


def test_a_slower_machine_records_fewer_repetitions_and_training_keeps_the_rest() -> None:
    plan = DemoPlan(budget_s=18 * 60)
    fast = size_plan(plan, _probe(0.5))
    slow = size_plan(plan, _probe(1.5))
    assert set(fast.repetitions.values()) == {MAX_REPETITIONS}
    for name in ("classification", "regression"):
        assert MIN_REPETITIONS <= slow.repetitions[name] <= fast.repetitions[name]
    assert sum(slow.repetitions.values()) < sum(fast.repetitions.values())
    episodes = {task.name: task.samples for task in plan.tasks}
    for sizing in (fast, slow):
        recorded = sum(sizing.repetitions[name] * count for name, count in episodes.items())
        assert sizing.data_s == pytest.approx(recorded * sizing.episode_s)
        at_floor = min(sizing.repetitions.values()) == MIN_REPETITIONS
        assert sizing.data_s <= plan.budget_s * DATA_SHARE or at_floor
        assert sizing.training_s == pytest.approx(
            plan.budget_s - sizing.data_s - sizing.reserve_s - 10.0
        )
        assert sizing.reserve_s == evaluation_reserve_s(_probe(0.5))
    # The fastest measured setting is the one training uses.
    assert (fast.threads, fast.bf16, fast.windows_per_s) == (2, True, 70.0)


def test_the_regression_task_records_more_repetitions_than_classification() -> None:
    weights = {task.name: task.repetition_weight for task in TASKS}
    assert weights["regression"] > weights["classification"]
    sizing = size_plan(DemoPlan(budget_s=18 * 60), _probe(2.5))  # 3.75 s an episode
    classification, regression = (
        sizing.repetitions["classification"],
        sizing.repetitions["regression"],
    )
    assert regression == math.floor(
        math.floor(18 * 60 * DATA_SHARE / sizing.episode_s)
        / sum(task.samples * task.repetition_weight for task in TASKS)
        * weights["regression"]
    )
    assert regression > classification >= MIN_REPETITIONS
    assert "regression × 1.5" in sizing.why


def _probe_fitting(repetitions: float) -> MachineProbe:
    """A probe of a machine on which this many repetitions of both tasks fill the data
    stages' limit (an episode recorded and built in 1.5 × the probe's record time)."""
    limit_s = data_limit_s(DemoPlan(budget_s=18 * 60), _probe(1.0))
    return _probe(limit_s / (repetitions * sum(task.samples for task in TASKS) * 1.5))


def test_the_floor_comes_down_only_as_far_as_the_allowance_needs() -> None:
    plan = DemoPlan(budget_s=18 * 60)
    sizing = size_plan(plan, _probe_fitting(11.5))  # 11 repetitions fit
    assert set(sizing.repetitions.values()) == {11} and "floor lowered" in sizing.why
    assert "floor lowered" not in size_plan(plan, _probe(2.5)).why


def test_the_recording_may_run_to_the_data_estimate_less_the_build() -> None:
    probe = _probe(2.5)  # 2.5 s to record an episode, 2.5 s to build it, 2 workers
    sizing = size_plan(DemoPlan(budget_s=18 * 60), probe)
    episodes = sizing.repetitions["classification"] * 5 + sizing.repetitions["regression"] * 8
    recording_s = recording_time_s(DemoPlan(budget_s=18 * 60), sizing, probe)
    assert recording_s == pytest.approx(sizing.data_s * DATA_OVERRUN - episodes * 1.25)
    assert recording_s == pytest.approx(episodes * 2.5 + sizing.data_s * (DATA_OVERRUN - 1))
    given = replace(DemoPlan(), repetitions=12)
    assert recording_time_s(given, size_plan(given, probe), probe) is None


def test_a_machine_too_slow_for_the_least_repetitions_records_inside_the_allowance() -> None:
    plan = DemoPlan(budget_s=18 * 60)
    probe = _probe_fitting(9.5)  # the data stages' limit holds 9 repetitions
    sizing = size_plan(plan, probe)
    assert set(sizing.repetitions.values()) == {DEADLINE_MIN_REPETITIONS}
    assert "floor lowered from 12" in sizing.why
    episodes = DEADLINE_MIN_REPETITIONS * (5 + 8)
    build_s = episodes * probe.build_share_s(plan.workers)
    recording_s = recording_time_s(plan, sizing, probe)
    assert recording_s is not None
    assert recording_s < sizing.data_s * DATA_OVERRUN - build_s  # the estimate is not the limit
    ends_s = probe.probe_s + recording_s + build_s + MIN_TRAINING_S + sizing.reserve_s
    assert ends_s == pytest.approx(plan.budget_s + OVERRUN_ALLOWANCE_S)
    # the 10 repetitions' data stages pass what fits, so the plan says when the run ends
    end_s = probe.probe_s + sizing.data_s + MIN_TRAINING_S + sizing.reserve_s
    assert sizing.ends_late.startswith(
        f"the whole run is estimated at {end_s / 60:.1f} min with 10 repetitions, the fewest"
    )
    assert sizing.why.endswith(sizing.ends_late)


def test_a_machine_that_fits_the_floor_is_not_told_it_ends_late() -> None:
    plan = DemoPlan(budget_s=18 * 60)
    assert size_plan(plan, _probe_fitting(11.5)).ends_late == ""  # 11 repetitions fit
    assert size_plan(plan, _probe(0.5)).ends_late == ""
    # given repetitions are never cut: 24 of them at 7.5 s an episode end past 20 min
    given = size_plan(replace(plan, repetitions=24), _probe(5.0)).ends_late
    assert "with the repetitions given" in given and given.endswith("it will end late")


def test_a_setting_far_slower_than_the_fastest_is_measured_by_its_first_step(monkeypatch) -> None:
    import torch

    from visclab.demo import probe as probe_module
    from visclab.models import autoencoder_training

    steps: list[bool] = []
    real_step = autoencoder_training.reconstruction_step

    def counted(*args, **kwargs):
        steps.append(True)
        return real_step(*args, **kwargs)

    monkeypatch.setattr(autoencoder_training, "reconstruction_step", counted)
    arch, cpu = named_architecture("compact"), torch.device("cpu")
    given_up = probe_module._training_speed(arch, 2, cpu, 1, False, False, give_up_after_s=0.0)
    assert len(steps) == 1 and given_up.windows_per_s > 0
    steps.clear()
    measured = probe_module._training_speed(arch, 2, cpu, 1, False, False, give_up_after_s=1e6)
    assert len(steps) >= 3 and measured.windows_per_s > 0  # warm-up, then 2 timed steps or more


def _small_probe(scratch: Path) -> MachineProbe:
    """The real probe, on the compact model at batch 4 and 320 × 240 episodes."""
    from visclab.demo.stages import protocol_path

    return probe_machine(
        named_architecture("compact"),
        batch_size=4,
        resolution=(320, 240),
        protocol=protocol_path("classification-5-fluids.yaml"),
        scratch=scratch,
        device="cpu",
    )


def test_a_bf16_setting_given_up_ends_the_bf16_trials(monkeypatch, tmp_path: Path) -> None:
    from visclab.demo import probe as probe_module

    tried: list[tuple[int, bool, bool]] = []

    def measured(arch, batch_size, device, threads, bf16, channels_last, give_up_after_s=None):
        tried.append((threads, bf16, channels_last))
        speed = 4.0 if bf16 else 40.0  # bf16 10 × slower: its first step gives it up
        return TrainingSpeed(threads, bf16, speed, channels_last, first_step_only=bf16)

    monkeypatch.setattr(probe_module, "_training_speed", measured)
    monkeypatch.setattr(probe_module, "_episode_costs", lambda *args: (1.0, 1.0))
    monkeypatch.setattr(probe_module, "parallel_slowdown", lambda processes: 1.0)
    monkeypatch.setattr(probe_module.os, "cpu_count", lambda: 2)
    probe = _small_probe(tmp_path)
    assert [t for t in tried if t[1]] == [(1, True, True)]
    assert [t for t in tried if not t[1]] == [(1, False, True), (2, False, True)]
    assert not probe.best.bf16


def test_repetitions_given_are_kept_and_a_crawling_machine_still_trains() -> None:
    given = size_plan(replace(DemoPlan(), repetitions=7), _probe(0.5))
    assert given.repetitions == {"classification": 7, "regression": 7} and "given" in given.why
    crawling = size_plan(DemoPlan(budget_s=5 * 60), _probe(12.0))
    assert set(crawling.repetitions.values()) == {DEADLINE_MIN_REPETITIONS}
    assert crawling.training_s >= 60.0


def test_probe_measures_this_machine(tmp_path: Path) -> None:
    probe = _small_probe(tmp_path)
    assert list(tmp_path.iterdir()) == []  # its scratch episodes are gone
    assert probe.device == "cpu" and probe.cpu_count >= 1
    settings = [(s.threads, s.bf16, s.channels_last) for s in probe.training]
    assert {(1, False, True), (1, True, True)} <= set(settings)
    bf16_settings = [s for s in probe.training if s.bf16]
    assert not any(s.first_step_only for s in bf16_settings[:-1])  # a given-up one ends them
    assert all(s.windows_per_s > 0 for s in probe.training if not s.bf16)
    # bf16 is measured, or ruled out whole where this machine's bf16 kernels gave a NaN
    bf16 = {s.windows_per_s > 0 for s in probe.training if s.bf16}
    assert bf16 in ({True}, {False})
    assert probe.best.windows_per_s == max(s.windows_per_s for s in probe.training)
    # Real episodes: a 9 s protocol episode as fast as it runs, then its rebuild.
    assert 0.05 < probe.record_episode_s < 30 and 0.01 < probe.build_episode_s < 30
    assert probe.episode_s(workers=1) > probe.episode_s(workers=2) > probe.record_episode_s
    assert probe.parallel_slowdown >= 1.0


def test_two_processes_on_one_core_show_as_a_parallel_slowdown() -> None:
    """The probe sees a busy machine: with this process (and so every process it starts)
    held to one core, two processes share it and each runs ≈ 2 × slower than one alone,
    whatever else the machine runs beside it."""
    import os

    from visclab.demo.probe import parallel_slowdown

    cores = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(cores)})
        shared = parallel_slowdown(2)
    finally:
        os.sched_setaffinity(0, cores)
    # 2 × on an idle core; one more job on that core makes it 1/2 vs 1/3 of it, 1.5 ×
    assert shared > 1.3, shared


def _configs(video_accuracy: float, window_accuracy: float, errors: list[float], rho: float):
    """Run records holding only the stored evaluation figures (``targets`` reads no more)."""
    from visclab.formats.run_config import (
        ClassificationFigures,
        EvaluationStamp,
        LevelFigures,
        RegressionFigures,
    )
    from visclab.models.run import RunConfig

    levels = [
        LevelFigures(sample=f"glycerol_{i}", label_cp=1.0 + i, videos=2, median_relative_error=e)
        for i, e in enumerate(errors)
    ]
    classification = ClassificationFigures(
        video_accuracy=video_accuracy,
        videos=10,
        window_accuracy=window_accuracy,
        windows=1380,
        videos_per_class={"oil": 2, "water": 2},
    )
    regression = {
        "unfrozen": RegressionFigures.model_construct(
            levels=levels, spearman_rho=rho, videos=2 * len(levels)
        )
    }
    return {
        "classification": RunConfig.model_construct(
            evaluation=EvaluationStamp.model_construct(classification=classification)
        ),
        "regression": RunConfig.model_construct(
            evaluation=EvaluationStamp.model_construct(classification=None, regression=regression)
        ),
    }


def test_targets_are_measured_met_or_missed_with_their_counts() -> None:
    rows = targets(_configs(1.0, 0.98, [0.05, 0.2], 0.97), None, elapsed_s=19 * 60)
    by_name = {row.name: row for row in rows}
    assert by_name["video-level accuracy"].met
    assert "2 oil, 2 water" in by_name["video-level accuracy"].measured
    assert by_name["window-level accuracy"].met
    assert by_name["unfrozen: glycerol_0 (1.00 cP)"].met
    assert not by_name["unfrozen: glycerol_1 (2.00 cP)"].met
    assert "2 videos" in by_name["unfrozen: glycerol_1 (2.00 cP)"].measured
    assert by_name["unfrozen: rank order (Spearman ρ)"].met
    assert by_name["wall time"].met and not any(row.stretch for row in rows)

    missed = targets(_configs(0.9, 0.96, [0.05], 0.5), None, elapsed_s=21 * 60)
    assert not any(row.met for row in missed if "accuracy" in row.name or "ρ" in row.name)
    assert not {row.name: row for row in missed}["wall time"].met


def test_the_real_videos_are_a_stretch_row_of_their_own() -> None:
    real = [
        RealVideoResult("oil_04_Masks", "oil", "oil", 0.9),
        RealVideoResult("water_10_Masks", "water", "coffee", 0.6),
    ]
    rows = targets(_configs(1.0, 0.98, [0.05], 0.97), real, elapsed_s=60)
    stretch = [row for row in rows if row.stretch]
    assert len(stretch) == 2 and stretch[0].measured == "1 of 2" and not stretch[0].met
    # The video named wrong carries no verdict here: it is not marked out of range.
    assert "marked out of the training range" in stretch[1].name
    assert stretch[1].measured == "0 of 1" and not stretch[1].met
    marked = [real[0], replace(real[1], class_range=RangeVerdict(False, 7.3, 2.1))]
    [row] = [
        r for r in targets(_configs(1.0, 0.98, [0.05], 0.97), marked, 60) if "marked out" in r.name
    ]
    assert row.met and row.measured == "1 of 1"
    assert not any("order of viscosity" in row.name for row in rows)  # no regression run

    # With the regression run's estimates, their order is a reference row, never counted.
    valued = [
        RealVideoResult("oil_04_Masks", "oil", "oil", 0.9, "oil", 27.5, 5.8),
        RealVideoResult("water_10_Masks", "water", "coffee", 0.6, "water", 1.0, 0.4),
        RealVideoResult("dish_02_Masks", "dish_soap", "oil", 0.5, None, 650.0, None, 98.0),
    ]
    [order] = [
        r
        for r in targets(_configs(1.0, 0.98, [0.05], 0.97), valued, 60)
        if "order of viscosity" in r.name
    ]
    assert order.met and not order.counted and order.measured == "1.000 over 3 videos"
    assert real_rank_rho(valued[:1]) == (None, 1)
    swapped = [replace(valued[0], clip_head_cp=0.1), *valued[1:]]
    assert real_rank_rho(swapped)[0] == pytest.approx(0.5)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.5, 1e4, allow_nan=False),
            st.one_of(st.none(), st.floats(1e-3, 1e5, allow_nan=False)),
        ),
        max_size=8,
    )
)
def test_real_rank_rho_is_a_correlation_or_none(pairs: list[tuple[float, float | None]]) -> None:
    real = [
        RealVideoResult(f"v{i}", "oil", "oil", 1.0, None, cp, est)
        for i, (cp, est) in enumerate(pairs)
    ]
    rho, ranked = real_rank_rho(real)
    assert ranked == sum(est is not None for _, est in pairs)
    assert rho is None or -1.0 - 1e-9 <= rho <= 1.0 + 1e-9


def test_time_spent_before_the_demo_comes_out_of_its_budget() -> None:
    probe = _probe(1.5)  # 2.25 s an episode recorded and built
    plan = DemoPlan(budget_s=18 * 60)
    late = replace(plan, spent_before_s=100.0)
    now, after_install = size_plan(plan, probe), size_plan(late, probe)
    assert data_limit_s(late, probe) == pytest.approx(data_limit_s(plan, probe) - 100.0)
    affordable = math.floor((18 * 60 - 100.0) * DATA_SHARE / 2.25)
    assert f"{affordable} episodes fit" in after_install.why
    assert "of the budget left after the 100 s spent before the demo began" in after_install.why
    assert sum(after_install.repetitions.values()) < sum(now.repetitions.values())
    assert after_install.training_s == pytest.approx(
        18 * 60 - after_install.data_s - after_install.reserve_s - probe.probe_s - 100.0
    )
    assert recording_time_s(late, after_install, probe) < recording_time_s(plan, now, probe)
    # an install that took the whole budget still plans the floor, and says the run ends late
    past = size_plan(replace(plan, spent_before_s=19 * 60.0), probe)
    assert set(past.repetitions.values()) == {DEADLINE_MIN_REPETITIONS}
    assert past.training_s == MIN_TRAINING_S and past.ends_late.endswith("it will end late")


def test_the_demo_clock_starts_at_the_wrappers_start() -> None:
    import time

    from visclab.demo import BEFORE_THE_DEMO, _Stopwatch

    watch = _Stopwatch(18 * 60, spent_before_s=95.0)
    assert 95.0 <= watch.elapsed_s() < 100.0
    assert watch.left_s() == pytest.approx(18 * 60 - watch.elapsed_s(), abs=0.1)
    assert watch.stages == {BEFORE_THE_DEMO: 95.0}
    assert _Stopwatch(60).stages == {}
    # `make demo` takes its start before the install and passes it on
    dry = (
        __import__("subprocess")
        .run(
            ["make", "-n", "demo"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parents[1],
        )
        .stdout
    )
    started = float(dry.split("--started-at")[1].split()[0])
    assert abs(time.time() - started) < 60


@pytest.mark.parametrize("ago_s", [float("nan"), float("inf"), -3600.0, 2 * 86400.0, 1e12])
def test_a_start_that_is_not_in_the_last_day_is_refused(tmp_path: Path, ago_s: float) -> None:
    import time

    from typer.testing import CliRunner

    from visclab.cli import app

    value = str(time.time() - ago_s) if math.isfinite(ago_s) else str(ago_s)
    result = CliRunner().invoke(
        app, ["demo", "--started-at", value, "--root", str(tmp_path / "lab")]
    )
    assert result.exit_code == 2, result.output  # a usage error before anything runs
    message = " ".join(result.output.replace("│", " ").split())  # the box wraps lines
    assert "is not a Unix time in the last day" in message
    assert not (tmp_path / "lab").exists()


def test_an_unknown_real_masks_folder_is_refused(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app
    from visclab.demo import DemoError

    result = CliRunner().invoke(app, ["demo", "--real-masks", str(tmp_path / "missing")])
    assert result.exit_code != 0
    assert isinstance(result.exception, DemoError)  # one message from `visclab`'s main
    assert "is not a folder of mask videos" in str(result.exception)
    assert not (tmp_path / "runs").exists()


def test_a_budget_that_is_not_a_number_of_minutes_is_refused(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app

    for value in ("inf", "nan", "1e9", "2"):
        result = CliRunner().invoke(app, ["demo", "--budget-min", value, "--root", str(tmp_path)])
        assert result.exit_code == 2, value  # a usage error before anything runs
    assert not any(tmp_path.iterdir())


def test_a_read_only_root_is_one_message_before_any_work(small_disk, read_only) -> None:
    from typer.testing import CliRunner

    from visclab.atomic_file import FileWriteError
    from visclab.cli import app

    root = read_only(small_disk(1 << 20))
    result = CliRunner().invoke(app, ["demo", "--root", str(root / "lab")])
    assert result.exit_code != 0
    assert isinstance(result.exception, FileWriteError)  # one message from `visclab`'s main
    assert "read-only" in str(result.exception)


def test_one_unsound_bf16_setting_rules_out_bf16_whole() -> None:
    from visclab.demo.probe import TrainingSpeed, sound_speeds

    speeds = [
        TrainingSpeed(threads=2, bf16=False, windows_per_s=60.0),
        TrainingSpeed(threads=2, bf16=True, windows_per_s=0.0),  # gave a NaN loss
        TrainingSpeed(threads=2, bf16=True, windows_per_s=130.0, channels_last=True),
    ]
    sound = sound_speeds(speeds)
    assert max(sound, key=lambda s: s.windows_per_s) == speeds[0]
    assert all(s.windows_per_s == 0.0 for s in sound if s.bf16)
    healthy = [speeds[0], speeds[2]]
    assert sound_speeds(healthy) == healthy


def test_a_missed_window_target_is_explained_by_the_stored_figures() -> None:
    from visclab.demo.report import WINDOW_REACH_SOURCE, _misses
    from visclab.formats.run_config import ClassificationFigures

    configs = _configs(0.75, 0.75, [0.05], 0.97)
    figures = configs["classification"].evaluation.classification  # type: ignore[union-attr]
    stored = figures.model_dump() | {"missed_windows_in_wrong_videos": 276, "wrong_videos": 2}
    configs["classification"].evaluation.classification = ClassificationFigures(**stored)  # type: ignore[union-attr]
    [line] = [m for m in _misses(configs, 0.374) if m.startswith("- window-level")]
    assert "276 of the 345 missed test windows lie in the 2 test videos" in line
    assert "names 37% of the validation windows" in line
    # The reach of any window head was measured on another day: cited as such, not quoted
    # as if this run had measured it.
    assert "measured apart from this run, on another day" in line
    assert f"({WINDOW_REACH_SOURCE})" in line and "97.1%" in line
    assert "82.0" not in line and "2026-" not in line
    # Met, or without the stored counts (an older run): no such line.
    assert not any("window-level" in m for m in _misses(_configs(1.0, 0.98, [0.05], 0.97), 0.4))
    assert not any("window-level" in m for m in _misses(_configs(0.75, 0.75, [0.05], 0.97), None))


def test_a_recording_cut_at_the_data_budget_is_kept_reported_and_resumed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A machine slower than its probe: the demo's recording stops between repetitions at
    the data stages' deadline, the session is used as it is and the report says so; the
    next run records the rest."""
    import io
    import time

    from rich.console import Console

    from visclab.collection.session_runner import RoundDeadline
    from visclab.demo import stages
    from visclab.demo.plan import DemoTask
    from visclab.stock_protocols import stock_protocol

    interleaved = tmp_path / "smoke-interleaved.yaml"
    smoke = stock_protocol("smoke.yaml").read_text()
    interleaved.write_text(smoke.replace("order: blocked", "order: interleaved"))
    monkeypatch.setattr(stages, "protocol_path", lambda name: interleaved)
    task = DemoTask("classification", "smoke-interleaved.yaml", 2, 1.0)
    plan = DemoPlan(root=tmp_path, resolution=(320, 240), tasks=(task,))
    console = Console(file=io.StringIO())
    passed = RoundDeadline(at_s=time.monotonic(), min_repetitions=1)
    session = stages.record(plan, task, 2, console, passed)
    assert sorted(p.name for p in (session / "episodes").glob("*.mcap")) == [
        "dish_soap_000.mcap",
        "water_000.mcap",
    ]
    note = stages.recording_note(task, session)
    assert note is not None and "2 of 4 planned episodes" in note
    assert stages.record(plan, task, 2, console) == session  # resumed, no deadline
    assert stages.recording_note(task, session) is None


def test_repetitions_beyond_a_session_plans_limit_are_a_usage_error(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app

    result = CliRunner().invoke(
        app, ["demo", "--repetitions", "100000", "--root", str(tmp_path / "lab")]
    )
    assert result.exit_code == 2, result.output  # before the probe, not after it
    assert not (tmp_path / "lab").exists()


def test_a_real_masks_folder_without_mask_videos_is_refused_before_any_work(
    tmp_path: Path,
) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app
    from visclab.demo import DemoError
    from visclab.demo.stages import check_real_masks

    empty = tmp_path / "EMPTYDIR"
    empty.mkdir()
    (empty / "notes.txt").write_text("no videos here")
    root = tmp_path / "lab"
    result = CliRunner().invoke(app, ["demo", "--real-masks", str(empty), "--root", str(root)])
    assert isinstance(result.exception, DemoError)  # one message from `visclab`'s main
    assert "holds no mask videos" in str(result.exception)
    assert not root.exists()
    videos = tmp_path / "videos" / "nested"
    videos.mkdir(parents=True)
    (videos / "Water_1_Masks.avi").write_bytes(b"")  # what the importer lists
    assert check_real_masks(tmp_path / "videos") == tmp_path / "videos"


def test_clip_head_misses_are_told_apart_by_the_measured_class_overlap() -> None:
    from visclab.demo.report import _overlap_lines
    from visclab.formats.run_config import ClipHeadFigures, VideoOutcome

    def figures(*outcomes: tuple[str, float, str]) -> ClipHeadFigures:
        return ClipHeadFigures(
            task="classification",
            videos=len(outcomes),
            video_accuracy=sum(t == p for t, _, p in outcomes) / len(outcomes),
            outcomes=[
                VideoOutcome(fluid_class=t, viscosity_cp=c, predicted=p) for t, c, p in outcomes
            ],
        )

    right = [("oil", 27.0, "oil"), ("dish_soap", 950.0, "dish_soap"), ("water", 1.0, "water")]
    [line] = _overlap_lines(figures(*right, ("coffee", 1.2, "water")))
    assert "1 of 4 test videos were drawn where" in line  # the coffee
    assert "coffee at 1.2 cP taken for water (in its zone)" in line
    assert "out of the simulated lab's physical reach for these draws" in line
    [line] = _overlap_lines(figures(*right, ("mango_juice", 58.0, "dish_soap")))
    assert "mango_juice at 58 cP taken for dish_soap (**not** a zone confusion)" in line
    assert "1 of the 1 misses are not a zone's confusion: the model's." in line
    # In a zone but taken for another fluid than the neighbour: not the zone's confusion;
    # nor is water, which has no zone of its own.
    [line] = _overlap_lines(figures(*right[:2], ("coffee", 1.2, "oil"), ("water", 1.0, "coffee")))
    assert "coffee at 1.2 cP taken for oil (**not** a zone confusion)" in line
    assert "water at 1 cP taken for coffee (**not** a zone confusion)" in line
    assert "Wrong:" not in _overlap_lines(figures(*right))[0]
    regression = ClipHeadFigures(task="regression", videos=3)
    assert _overlap_lines(regression) == []


def test_the_reserve_after_training_grows_as_the_machine_s_fp32_rate_falls() -> None:
    def reserve_at(*speeds: TrainingSpeed) -> float:
        return evaluation_reserve_s(_probe(2.0, speeds))

    reference = reserve_at(TrainingSpeed(1, False, RESERVE_REFERENCE_WINDOWS_PER_S))
    assert reference == pytest.approx(RESERVE_REFERENCE_S)
    half_as_fast = reserve_at(TrainingSpeed(1, False, RESERVE_REFERENCE_WINDOWS_PER_S / 2))
    assert half_as_fast == pytest.approx(2 * RESERVE_REFERENCE_S)
    # the fastest fp32 setting counts, a faster bf16 one does not (the heads run in fp32)
    with_bf16 = reserve_at(
        TrainingSpeed(1, False, RESERVE_REFERENCE_WINDOWS_PER_S),
        TrainingSpeed(2, False, RESERVE_REFERENCE_WINDOWS_PER_S / 2),
        TrainingSpeed(2, True, 10 * RESERVE_REFERENCE_WINDOWS_PER_S),
    )
    assert with_bf16 == pytest.approx(RESERVE_REFERENCE_S)
    assert reserve_at(TrainingSpeed(2, False, 1e6)) == MIN_EVALUATION_RESERVE_S
    # a slower machine keeps more for the end, so its training is guaranteed less
    plan = DemoPlan(budget_s=18 * 60)
    fast = size_plan(plan, _probe(2.0, (TrainingSpeed(2, False, 120.0),)))
    slow = size_plan(plan, _probe(2.0, (TrainingSpeed(2, False, 40.0),)))
    assert fast.data_s == slow.data_s
    assert slow.reserve_s == pytest.approx(3 * fast.reserve_s)
    assert slow.training_s == pytest.approx(fast.training_s - (slow.reserve_s - fast.reserve_s))

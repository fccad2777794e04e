"""Robot-state encoding at 100 Hz: our CDR templates vs ``mcap-ros2-support``, same run.

For one recorder-like state sample, the time per message of

* ``visclab.episode_log.codec`` (``encode_joint_state``, ``encode_wrench``:
  bytes laid out once, only stamp and doubles filled in; ``encode_pose``: protobuf);
* the reference CDR encoder of ``mcap-ros2-support`` fed the equivalent message dicts
  (the dict building is timed separately and not included);

and of a whole ``EpisodeWriter.write_state`` (all its messages into the MCAP chunk). The
outputs are checked byte-identical before timing. Hot-loop figures: in a recording the
writer thread runs these right after a wake-up, where they cost several times more
(``bench_record.py`` reports that in-situ cost as ``state_writes``).

    .venv/bin/python benchmarks/bench_state_encode.py [--samples 20000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from visclab.episode_log import codec
from visclab.episode_log.writer import EpisodeWriter
from visclab.formats.log_schema import EpisodeMetadata, RobotStateSample


def _sample(i: int) -> RobotStateSample:
    a = i * 1e-3
    return RobotStateSample(
        time_ns=1_765_000_000_000_000_000 + i * 10_000_000,
        joint_positions_rad=tuple(a + k * 0.1 for k in range(7)),
        joint_velocities_rad_s=tuple(-a + k * 0.01 for k in range(7)),
        joint_efforts_nm=tuple(a * k for k in range(7)),
        finger_positions_m=(0.025, 0.025),
        ee_position_m=(0.4 + a, 0.0, 0.2),
        ee_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
        ee_force_n=(1.0, -2.0, 60.0 - a),
        ee_torque_nm=(0.1, 0.2, 0.3),
        gripper_width_m=0.05,
        grasp_force_n=60.0,
        grasped=True,
    )


def per_call_us(function: Callable[[], object], calls: int) -> float:
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        best = min(best, time.perf_counter() - start)
    return best / calls * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    args = parser.parse_args()
    sample = _sample(7)
    joint_ref = codec.reference_ros2_encoder("sensor_msgs/msg/JointState")
    wrench_ref = codec.reference_ros2_encoder("geometry_msgs/msg/WrenchStamped")
    cases = [
        ("joint_states", codec.encode_joint_state, joint_ref, codec.joint_state_message),
        ("ee_wrench", codec.encode_wrench, wrench_ref, codec.wrench_message),
    ]
    n = args.samples
    print(f"{'message':<14}{'ours µs':>10}{'reference µs':>14}{'dict µs':>10}{'speed-up':>10}")
    for name, ours, reference, as_dict in cases:
        message = as_dict(sample)
        if ours(sample) != reference(message):
            raise SystemExit(f"{name}: our bytes differ from the reference encoder's")
        ours_us = per_call_us(lambda o=ours: o(sample), n)
        ref_us = per_call_us(lambda r=reference, m=message: r(m), max(n // 10, 1))
        dict_us = per_call_us(lambda d=as_dict: d(sample), n)
        print(f"{name:<14}{ours_us:>10.2f}{ref_us:>14.2f}{dict_us:>10.2f}{ref_us / ours_us:>9.1f}×")
    print(
        f"{'ee_pose':<14}{per_call_us(lambda: codec.encode_pose(sample), n):>10.2f}"
        f"{'(protobuf)':>14}"
    )
    samples = [_sample(i) for i in range(n)]
    with tempfile.TemporaryDirectory() as tmp:
        meta = EpisodeMetadata(
            episode_id="bench/state",
            session_id="bench",
            sample="water",
            repetition=0,
            fluid_class="water",
            viscosity_cp=1.0,
            viscosity_provenance="benchmark",
        )
        writer = EpisodeWriter(Path(tmp) / "state.mcap", meta)
        start = time.perf_counter()
        for s in samples:
            writer.write_state(s)
        write_us = (time.perf_counter() - start) / n * 1e6
        writer.close()
    print(
        f"EpisodeWriter.write_state: {write_us:.1f} µs per sample (4 messages), "
        f"{write_us * 100 / 1e4:.2f} % of one core at 100 Hz"
    )


if __name__ == "__main__":
    main()

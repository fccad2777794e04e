"""The Ray engine and logs in S3-compatible storage, with the real components: a local Ray
cluster (2 CPUs) and a moto S3 server on 127.0.0.1 speaking the S3 HTTP protocol."""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from visclab.cli import app
from visclab.collection.session import SessionOptions
from visclab.errors import VisclabError
from visclab.processing import DatasetStore, ProcessingConfig, build_dataset
from visclab.processing.engines import RAY_RETRIES, RayEngine
from visclab.processing.from_logs import process_log
from visclab.processing.options import BuildOptions
from visclab.processing.runner import build_store

pytestmark = pytest.mark.cluster

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"
BUCKET = "visclab-logs"
runner = CliRunner()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DatasetStore]:
    """The smoke protocol's 4 episodes (320 × 240) and their dataset built locally."""
    from visclab.collection import record_session

    root = tmp_path_factory.mktemp("lab")
    session = record_session(
        PROTOCOLS / "smoke.yaml",
        SessionOptions(fast=True, yes=True, resolution=(320, 240), out=root),
    ).session_dir
    return session, build_dataset([session], root / "local", options=BuildOptions(workers=1))


@pytest.fixture(scope="module")
def s3(lab: tuple[Path, DatasetStore]) -> Iterator[str]:
    """A moto S3 server on 127.0.0.1 holding the session's logs; yields their URL.

    Credentials and endpoint come the standard AWS way (environment variables), set
    before Ray starts so its workers inherit them as a cluster node's would.
    """
    import boto3
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    saved = dict(os.environ)
    os.environ.update(
        AWS_ACCESS_KEY_ID="visclab-test",
        AWS_SECRET_ACCESS_KEY="visclab-test-secret",
        AWS_DEFAULT_REGION="us-east-1",
        AWS_ENDPOINT_URL=f"http://{host}:{port}",
        AWS_EC2_METADATA_DISABLED="true",
    )
    client = boto3.client("s3")
    client.create_bucket(Bucket=BUCKET)
    session, _ = lab
    for log in sorted((session / "episodes").glob("*.mcap")):
        client.upload_file(str(log), BUCKET, f"sessions/{session.name}/episodes/{log.name}")
    try:
        yield f"s3://{BUCKET}/sessions/"
    finally:
        os.environ.clear()
        os.environ.update(saved)
        server.stop()


@pytest.fixture(scope="module")
def ray_cluster(s3: str) -> Iterator[None]:
    """One local Ray for the module (2 CPUs); the engines use it instead of starting one."""
    import ray

    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
    )
    # This module is not importable in Ray's workers: send its functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        yield
    finally:
        ray.shutdown()


def _videos_without_sources(store: DatasetStore) -> list[dict]:
    manifest = json.loads((store.path / "manifest.json").read_text())
    for video in manifest["videos"]:
        video.pop("source")
    return manifest["videos"]


def test_ray_build_from_s3_is_the_local_build(lab, s3: str, ray_cluster, tmp_path: Path):
    session, local = lab
    out = tmp_path / "from-s3"
    result = runner.invoke(
        app, ["build-dataset", s3, "--out", str(out), "--engine", "ray", "--workers", "2"]
    )
    assert result.exit_code == 0, result.output
    assert "processing logs" in result.output and "4/4" in result.output
    built = DatasetStore.open(out)
    assert (out / "frames.npy").read_bytes() == (local.path / "frames.npy").read_bytes()
    assert _videos_without_sources(built) == _videos_without_sources(local)
    # Provenance: the object's URL and the sha256 of its bytes (the local file's).
    for video, before in zip(built.videos, local.videos, strict=True):
        name = Path(before.source).name
        assert video.source == f"{s3}{session.name}/episodes/{name}"
        assert video.sha256 == before.sha256
    build_record = json.loads((out / "build.json").read_text())
    assert build_record["engine"] == "ray"
    assert "visclab-test" not in (out / "manifest.json").read_text() + json.dumps(build_record)

    # --reuse on Ray: the objects are hashed where they are read; all four are reused.
    again = tmp_path / "reused"
    reused = build_dataset([s3], again, reuse=out, options=BuildOptions(engine=RayEngine(2)))
    assert (again / "manifest.json").read_bytes() == (out / "manifest.json").read_bytes()
    assert json.loads((again / "build.json").read_text())["reused_videos"] == [
        v.id for v in reused.videos
    ]


def test_ray_build_of_local_paths_is_byte_identical(lab, ray_cluster, tmp_path: Path) -> None:
    session, local = lab
    logs = sorted((session / "episodes").glob("*.mcap"))
    with RayEngine(2) as engine:
        built = build_dataset(logs[::-1], tmp_path / "ray", options=BuildOptions(engine=engine))
    for name in ("frames.npy", "manifest.json"):
        assert (built.path / name).read_bytes() == (local.path / name).read_bytes()


def _dying_worker(path: Path, config: ProcessingConfig, *, marks: Path, always: str, once: str):
    """Kills its own process (as the OOM killer or an operator would) for some logs."""
    mark = marks / f"{path.name}.died"
    if path.name == always or (path.name == once and not mark.exists()):
        mark.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return process_log(path, config)


def test_killed_workers_are_retried_then_reported(lab, ray_cluster, tmp_path: Path) -> None:
    session, local = lab
    logs = sorted((session / "episodes").glob("*.mcap"))
    marks = tmp_path / "marks"
    marks.mkdir()
    worker = functools.partial(_dying_worker, marks=marks, always=logs[3].name, once=logs[1].name)
    config = local.config  # scale pinned: every log goes to the cluster at once
    with RayEngine(2) as engine:
        store = build_store(
            logs,
            tmp_path / "ds",
            worker,
            config,
            kind="logs",
            options=BuildOptions(
                workers=2,
                strict=False,
                test_fraction=0.2,
                seed=0,
                folds=None,
                force=False,
                on_progress=None,
                val_fraction=0.1,
                engine=engine,
            ),
        )
    assert (marks / f"{logs[1].name}.died").exists()  # it died once and was retried
    assert [v.source for v in store.videos] == [str(p) for p in logs[:3]]
    np_frames = {v.id: store.video_frames(i) for i, v in enumerate(store.videos)}
    for i, before in enumerate(local.videos[:3]):
        after = store.videos[i]
        assert (after.sha256, after.crop_box, after.details) == (
            before.sha256,
            before.crop_box,
            before.details,
        )
        assert (np_frames[after.id] == local.video_frames(i)).all()
    [skipped] = store.skipped
    assert skipped.source == str(logs[3])
    assert f"its Ray worker died {RAY_RETRIES + 1} times" in skipped.reason


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("ftpx://host/logs/", "unknown storage scheme 'ftpx'"),
        (f"s3://{BUCKET}-missing/sessions/", f"bucket '{BUCKET}-missing' does not exist"),
        (f"s3://{BUCKET}/no/such/prefix/", f"s3://{BUCKET}/no/such/prefix/ does not exist"),
    ],
)
def test_bad_urls_are_one_clear_message(s3: str, tmp_path: Path, url: str, message: str):
    result = runner.invoke(app, ["build-dataset", url, "--out", str(tmp_path / "ds")])
    assert isinstance(result.exception, VisclabError), result.output
    assert message in str(result.exception)
    assert not (tmp_path / "ds").exists()


def test_missing_credentials_are_one_clear_message(
    s3: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import s3fs

    for name in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_PROFILE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", str(tmp_path / "none"))
    monkeypatch.setenv("AWS_CONFIG_FILE", str(tmp_path / "none"))
    s3fs.S3FileSystem.clear_instance_cache()
    try:
        result = runner.invoke(app, ["build-dataset", s3, "--out", str(tmp_path / "ds")])
    finally:
        s3fs.S3FileSystem.clear_instance_cache()
    assert isinstance(result.exception, VisclabError), result.output
    assert "no usable storage credentials" in str(result.exception)
    assert "AWS_ACCESS_KEY_ID" in str(result.exception)


@pytest.fixture(scope="module")
def lab_run(lab: tuple[Path, DatasetStore], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny autoencoder and classifier trained on the lab's dataset (1 epoch)."""
    from visclab.models import train_autoencoder, train_classifier
    from visclab.models.architecture import ArchitectureConfig
    from visclab.models.training import TrainConfig

    _, store = lab
    run = tmp_path_factory.mktemp("runs") / "run"
    arch = ArchitectureConfig(channels=(4, 8, 8), fc_hidden=(64,), latent_dim=16, head_hidden=(32,))
    config = TrainConfig(
        epochs=1, batch_size=16, lr=1e-3, num_threads=1, device="cpu", window_stride=8
    )
    train_autoencoder(store.path, run, config, arch=arch, show_progress=False)
    train_classifier(run, window_stride=4, device="cpu", num_threads=1)
    return run


def test_batch_predict_from_s3_on_ray(lab, lab_run: Path, s3: str, ray_cluster, tmp_path: Path):
    import pyarrow.parquet as pq

    from visclab.models import predict

    session, local = lab
    table = tmp_path / "predictions.parquet"
    args = ["predict", str(lab_run), s3, "--engine", "ray", "--device", "cpu", "--out"]
    result = runner.invoke(app, [*args, str(table)])
    assert result.exit_code == 0, result.output
    rows = pq.read_table(table).to_pylist()
    assert [row["source"] for row in rows] == [
        f"{s3}{session.name}/episodes/{Path(v.source).name}" for v in local.videos
    ]
    config_sha = hashlib.sha256((lab_run / "config.json").read_bytes()).hexdigest()
    for row, video in zip(rows, local.videos, strict=True):
        expected = predict(lab_run, video.source, device="cpu")
        assert row["run_sha256"] == config_sha and row["error"] is None
        assert row["fluid_class"] == expected.fluid_class
        assert row["windows"] == len(expected.window_starts) == 138
        means = expected.window_class_probs.mean(axis=0)
        for name, p in zip(expected.classes, means, strict=True):
            assert row[f"p_{name}"] == pytest.approx(float(p), abs=1e-6)

    # .csv needs no pyarrow; a damaged object is its row's error, the others still come.
    import boto3

    boto3.client("s3").put_object(Bucket=BUCKET, Key="damaged/broken.mcap", Body=b"not a log")
    csv_table = tmp_path / "predictions.csv"
    missing = f"s3://{BUCKET}/damaged/broken.mcap"
    one = f"{s3}{session.name}/episodes/{Path(local.videos[0].source).name}"
    result = runner.invoke(
        app, ["predict", str(lab_run), one, missing, "--device", "cpu", "--out", str(csv_table)]
    )
    assert result.exit_code == 0, result.output
    lines = list(csv.DictReader(csv_table.open()))
    assert [line["source"] for line in lines] == [missing, one]  # sorted, as datasets
    assert lines[1]["fluid_class"] == rows[0]["fluid_class"] and lines[1]["error"] == ""
    assert lines[0]["error"].startswith(missing) and "visclab-stage" not in lines[0]["error"]


def test_info_reads_a_log_from_s3(lab, s3: str) -> None:
    session, local = lab
    name = Path(local.videos[0].source).name
    url = f"{s3}{session.name}/episodes/{name}"
    result = runner.invoke(app, ["info", url, "--json"])
    assert result.exit_code == 0, result.output
    [entry] = json.loads(result.output)
    assert entry["path"] == url and entry["frames"] > 150 and not entry["truncated"]


def test_import_masks_from_an_s3_glob_on_ray(mask_videos_dir: Path, s3, ray_cluster, tmp_path):
    import boto3

    from visclab.processing import import_masks

    names = ("oil_04_Masks.avi", "water_10_Masks.avi")
    local_dir = tmp_path / "masks"
    local_dir.mkdir()
    for name in names:
        (local_dir / name).write_bytes((mask_videos_dir / name).read_bytes())
        boto3.client("s3").upload_file(str(local_dir / name), BUCKET, f"masks/{name}")
    local = import_masks([local_dir], tmp_path / "local")
    with RayEngine(2) as engine:
        remote = import_masks(
            [f"s3://{BUCKET}/masks/*_Masks.avi"],
            tmp_path / "s3",
            options=BuildOptions(engine=engine),
        )
    assert (remote.path / "frames.npy").read_bytes() == (local.path / "frames.npy").read_bytes()
    assert [v.source for v in remote.videos] == [f"s3://{BUCKET}/masks/{n}" for n in names]
    assert [v.sha256 for v in remote.videos] == [v.sha256 for v in local.videos]


def test_session_json_in_the_bucket_excludes_discarded_episodes(lab, s3: str, tmp_path: Path):
    import boto3

    session, local = lab
    manifest = json.loads((session / "session.json").read_text())
    for entry in manifest["episodes"]:
        if entry["stem"] == "water_001":
            entry["status"], entry["reason"] = "discarded", "discarded by the operator"
    client = boto3.client("s3")
    prefix = f"marked/{session.name}"
    client.put_object(Bucket=BUCKET, Key=f"{prefix}/session.json", Body=json.dumps(manifest))
    for log in sorted((session / "episodes").glob("*.mcap")):
        client.upload_file(str(log), BUCKET, f"{prefix}/episodes/{log.name}")
    store = build_dataset([f"s3://{BUCKET}/marked/"], tmp_path / "ds", local.config)
    assert sorted(Path(v.source).stem for v in store.videos) == [
        "dish_soap_000",
        "dish_soap_001",
        "water_000",
    ]
    [skipped] = store.skipped
    assert skipped.source == f"s3://{BUCKET}/{prefix}/episodes/water_001.mcap"
    assert "marks this episode discarded (discarded by the operator)" in skipped.reason

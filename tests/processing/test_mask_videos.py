"""Import of the paper authors' real mask videos (skips when the folder is absent)."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from visclab.formats.build_config import ProcessingConfig
from visclab.masks.blobs import keep_fluid_strip
from visclab.processing import (
    DatasetStore,
    ProcessingError,
    WindowDataset,
    clip_from_mask_video,
    import_masks,
)
from visclab.processing.mask_videos import read_mask_video
from visclab.processing.options import BuildOptions

MASKS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "vid2visc-masks"
PAPER_CLASSES = {"coffee", "dish_soap", "mango_juice", "oil", "water"}


@pytest.fixture(scope="module")
def paper_store(tmp_path_factory: pytest.TempPathFactory) -> DatasetStore:
    if not MASKS.is_dir() or not any(MASKS.glob("*_Masks.avi")):
        pytest.skip(f"mask videos not present at {MASKS}")
    return import_masks([MASKS], tmp_path_factory.mktemp("masks") / "paper5")


def test_five_videos_138_windows_each(paper_store: DatasetStore) -> None:
    assert len(paper_store.videos) == 5
    assert set(paper_store.classes) == PAPER_CLASSES
    everything = WindowDataset(paper_store, "all")
    assert len(everything) == 5 * 138
    for i in range(5):
        assert paper_store.windows(i).shape == (138, 12, 40, 100)
        assert int((everything.index[:, 0] == i).sum()) == 138
    window, label, video = everything[137]
    assert tuple(window.shape) == (1, 12, 40, 100)
    assert paper_store.classes[label] == paper_store.videos[video].fluid_class
    water = next(v for v in paper_store.videos if v.sample == "water")
    assert water.fluid_class == "water" and water.viscosity_cp == 1.0
    # 5 videos: one held out for the test, one of the rest for validation.
    assert len(paper_store.indices("test")) == 1 and len(paper_store.indices("val")) == 1
    assert len(paper_store.indices("train")) == 3


def test_fluid_inside_the_crop(paper_store: DatasetStore) -> None:
    for i, video in enumerate(paper_store.videos):
        assert video.fluid_kept_fraction >= 0.99, video
        frames = paper_store.video_frames(i)
        assert frames.reshape(150, -1).sum(axis=1).min() > 50  # fluid in every frame
        border = frames[:, [0, -1], :].sum() + frames[:, :, [0, -1]].sum()
        assert border == 0  # nothing touches the crop's edge
        # One scale for the dataset: the same crop size for every video.
        assert video.crop_box[2:] == paper_store.videos[0].crop_box[2:]
    assert paper_store.config.pixels_per_cm is not None


def test_stray_lid_blob_is_dropped_and_strip_kept(mask_videos_dir: Path) -> None:
    raw = read_mask_video(mask_videos_dir / "water_10_Masks.avi", ProcessingConfig())
    frame = raw[5]
    count, labels, stats, _ = cv2.connectedComponentsWithStats(frame)
    assert count >= 3  # the strip and at least one separate blob (the lid) in this frame
    cleaned = keep_fluid_strip(frame)
    lid_region = (slice(315, 350), slice(548, 600))  # seen in the video: right of the strip
    assert frame[lid_region].sum() > 100 and cleaned[lid_region].sum() == 0
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    np.testing.assert_array_equal(cleaned, (labels == largest).astype(np.uint8))


def test_broken_strip_pieces_kept_small_blobs_dropped() -> None:
    mask = np.zeros((120, 300), np.uint8)
    mask[50:70, 20:150] = 1  # left piece of the strip
    mask[52:70, 160:260] = 1  # right piece, split off by a segmentation gap
    mask[55:62, 270:280] = 1  # lid blob beside the strip
    mask[5:25, 100:120] = 1  # gripper blob above the strip
    cleaned = keep_fluid_strip(mask)
    assert cleaned[50:70, 20:150].all() and cleaned[52:70, 160:260].all()
    assert cleaned.sum() == 130 * 20 + 100 * 18


def test_rebuild_is_byte_identical_with_any_workers(
    mask_videos_dir: Path, tmp_path: Path, paper_store: DatasetStore
) -> None:
    again = import_masks([mask_videos_dir], tmp_path / "again", options=BuildOptions(workers=2))
    for name in ("frames.npy", "manifest.json"):
        assert (again.path / name).read_bytes() == (paper_store.path / name).read_bytes()


def test_clip_from_mask_video_matches_the_dataset(paper_store: DatasetStore) -> None:
    video = paper_store.videos[2]
    clip = clip_from_mask_video(video.source, paper_store.config)
    np.testing.assert_array_equal(clip, paper_store.video_frames(2))


def test_bad_inputs_are_skipped_with_reasons(mask_videos_dir: Path, tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy(mask_videos_dir / "oil_04_Masks.avi", inputs / "oil_04_Masks.avi")
    shutil.copy(mask_videos_dir / "water_10_Masks.avi", inputs / "juice_01_Masks.avi")
    (inputs / "coffee_09_Masks.avi").write_bytes(b"not a video at all")
    store = import_masks([inputs], tmp_path / "ds")
    assert [v.id for v in store.videos] == ["oil_04_Masks"]
    reasons = {Path(s.source).name: s.reason for s in store.skipped}
    assert set(reasons) == {"juice_01_Masks.avi", "coffee_09_Masks.avi"}
    assert "unknown sample 'juice'" in reasons["juice_01_Masks.avi"]
    assert "--labels" in reasons["juice_01_Masks.avi"]
    assert (
        "cannot open" in reasons["coffee_09_Masks.avi"]
        or "no frame" in reasons["coffee_09_Masks.avi"]
    )
    with pytest.raises(ProcessingError, match=r"coffee_09_Masks\.avi.*--strict"):
        import_masks([inputs], tmp_path / "strict", options=BuildOptions(strict=True))
    assert not (tmp_path / "strict").exists()

    labels = tmp_path / "labels.yaml"
    labels.write_text(
        "samples:\n  juice: {fluid_class: water, viscosity_cp: 1.0}\n"
        "  oil: {fluid_class: oil, viscosity_cp: 28}\n"
    )
    (inputs / "coffee_09_Masks.avi").unlink()
    mapped = import_masks([inputs], tmp_path / "mapped", labels=labels)
    assert {v.sample: v.viscosity_cp for v in mapped.videos} == {"juice": 1.0, "oil": 28.0}


def test_too_short_video_is_reported(mask_videos_dir: Path) -> None:
    config = ProcessingConfig(frames=150, offset_frames=20)  # the videos have 162 frames
    with pytest.raises(ProcessingError, match=r"only 162 frames, need 170"):
        clip_from_mask_video(mask_videos_dir / "dish_02_Masks.avi", config)


def test_a_video_that_is_not_a_mask_video_is_refused(tmp_path: Path) -> None:
    """Issue 38 item 11: ``predict`` answered a random-noise colour video "dish_soap (100 %
    of 138 windows)". A mask video is binary (fluid white on black)."""
    import cv2
    import numpy as np

    from visclab.processing import ProcessingError
    from visclab.processing.mask_videos import clip_from_mask_video

    path = tmp_path / "noise_00_Masks.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(160):
        writer.write(rng.integers(0, 256, (120, 160, 3), np.uint8))
    writer.release()
    with pytest.raises(ProcessingError, match="not a mask video"):
        clip_from_mask_video(path)


@pytest.mark.parametrize("white_share", [0.5, 0.1, 0.02])
def test_a_binary_video_that_is_not_one_fluid_region_is_refused(
    tmp_path: Path, white_share: float
) -> None:
    """Issue 38 item 11: black-and-white noise passes the binary check; a mask video also
    shows one fluid region that persists from frame to frame."""
    import cv2
    import numpy as np

    from visclab.processing import ProcessingError
    from visclab.processing.mask_videos import clip_from_mask_video

    path = tmp_path / "speckle_00_Masks.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    rng = np.random.default_rng(1)
    for _ in range(160):
        white = rng.random((120, 160)) < white_share
        writer.write(np.repeat((white * 255).astype(np.uint8)[:, :, None], 3, axis=2))
    writer.release()
    with pytest.raises(ProcessingError, match=r"not a mask video: .*(region|overlap)"):
        clip_from_mask_video(path)


def test_the_papers_mask_videos_pass_the_region_check() -> None:
    import cv2
    import numpy as np

    from visclab.processing.mask_videos import _region_problem

    videos = sorted(MASKS.glob("*_Masks.avi")) if MASKS.is_dir() else []
    if not videos:
        pytest.skip(f"the paper's mask videos are not at {MASKS}")
    for video in videos:
        capture = cv2.VideoCapture(str(video))
        masks = []
        while len(masks) < 160:
            ok, image = capture.read()
            if not ok:
                break
            plane = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            masks.append((plane > 127).astype(np.uint8))
        capture.release()
        assert _region_problem(masks) is None, video.name

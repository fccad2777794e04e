"""Load a ``visclab export lerobot`` folder with the real lerobot (docs/export.md, "Checks").

Not part of the test suite: lerobot is no dependency of visclab. Run it with a scratch
venv's Python that has lerobot installed (docs/export.md says which version was run):

    python3.11 -m venv /tmp/lr && /tmp/lr/bin/pip install "lerobot==0.4.4"
    HF_HUB_OFFLINE=1 /tmp/lr/bin/python tools/lerobot_check.py EXPORT_DIR [--backend pyav]

It opens the dataset, reads every episode's first and last frame (videos decoded at
``from_timestamp + timestamp`` within lerobot's ``tolerance_s``), a window with
``delta_timestamps``, a shuffled DataLoader batch and the stats, and prints ``OK``.
"""

from __future__ import annotations

import argparse

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

CAMERA = "observation.images.camera"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", help="the export folder")
    parser.add_argument("--backend", default="pyav", help="lerobot's video_backend")
    args = parser.parse_args()
    repo_id = "visclab/export-check"  # never fetched: root holds the dataset
    dataset = LeRobotDataset(repo_id, root=args.root, video_backend=args.backend)
    print(dataset)
    print(f"fps {dataset.fps}, {dataset.num_episodes} episodes, {dataset.num_frames} frames")
    for episode in range(dataset.meta.total_episodes):
        row = dataset.meta.episodes[episode]
        for index in (row["dataset_from_index"], row["dataset_to_index"] - 1):
            item = dataset[index]
            assert item["episode_index"].item() == episode
            assert item[CAMERA].shape[0] == 3
    print(f"every episode's first and last frame decoded (tolerance_s {dataset.tolerance_s})")
    fps = dataset.fps
    windows = LeRobotDataset(
        repo_id,
        root=args.root,
        video_backend=args.backend,
        delta_timestamps={CAMERA: [-2 / fps, -1 / fps, 0.0], "observation.state": [-1 / fps, 0.0]},
    )
    item = windows[0]
    print("window", tuple(item[CAMERA].shape), "padded", item[f"{CAMERA}_is_pad"].tolist())
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=8, shuffle=True)))
    print("batch", tuple(batch["observation.state"].shape), batch["task"][0])
    print("camera mean", dataset.meta.stats[CAMERA]["mean"].reshape(-1).tolist())
    print("OK")


if __name__ == "__main__":
    main()

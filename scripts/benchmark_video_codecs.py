"""How camera frames are stored, measured: fidelity to the render, read time, disk size, recording time.

Records the same expert episodes (seeds 0, 1, ...) of one pixel task three times with `record_dataset` —
PNG images in the parquet files, LeRobot's default AV1 video, and the recorder's `lossless` video
(H.264 CRF 0, 4:4:4) — then, per storage:

* ``max_abs_diff`` and ``pixels_off_per_frame``: every episode's first frame as `dataset[i]` returns it
  against the env's own render after ``reset(seed)`` (the PNG frame is that render bit for bit), the
  largest change of a channel (0..1) and how many pixels of a frame move by more than 0.1 in some channel;
* ``dataset_item_ms``: `dataset[i]` with two observation frames of every camera (what a training sample
  holds), median over --reads random indices after a warm-up, one thread;
* ``disk_mb`` and ``record_s``.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 python scripts/benchmark_video_codecs.py
    python scripts/benchmark_video_codecs.py --task FetchPush-v4 --cameras front,side --episodes 4

Writes benchmarks/video_codecs_<task>.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STORAGES = {"png": dict(use_videos=False), "av1": dict(video_codec="av1"), "lossless": dict(video_codec="lossless")}


def first_frames(ds, key: str) -> list[np.ndarray]:
    """Each episode's first frame of camera `key` as stored, float (H, W, C) in 0..1."""
    starts = [int(i) for i in ds.meta.episodes["dataset_from_index"]]
    return [ds[i][key].permute(1, 2, 0).numpy() for i in starts]


def renders(cfg, seeds: range) -> list[dict[str, np.ndarray]]:
    """The env's own first frame of every camera after reset(seed), float (H, W, C) in 0..1."""
    env = cfg.make()
    try:
        return [{k: v / 255.0 for k, v in env.reset(seed=s)[0]["pixels"].items()} for s in seeds]
    finally:
        env.close()


def measure(task: str, storage: str, workdir: Path, episodes: int, reads: int, cfg_kwargs: dict) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ddpm_head.envs.configs import config_for_task
    from lerobot_ddpm_head.recording.recorder import record_dataset

    root, repo_id = workdir / storage, f"local/codec_{storage}"
    t0 = time.perf_counter()
    record_dataset(task, n_episodes=episodes, root=root, repo_id=repo_id, progress=False,
                   **STORAGES[storage], **cfg_kwargs)  # fmt: skip
    record_s = time.perf_counter() - t0
    meta = LeRobotDataset(repo_id, root=root).meta
    cams = [k for k in meta.features if k.startswith("observation.images.")]
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps={k: [-1 / meta.fps, 0.0] for k in cams})
    # fidelity: every camera's first frame of every episode against the render of the same seed
    ref = renders(config_for_task(task, **cfg_kwargs), range(episodes))
    stored = LeRobotDataset(repo_id, root=root)
    diffs = np.stack(
        [np.abs(f - r[k.split(".")[-1]]) for k in cams for f, r in zip(first_frames(stored, k), ref, strict=True)]
    )  # (episodes x cameras, H, W, C)
    rng = np.random.default_rng(0)
    idx = [int(i) for i in rng.integers(0, len(ds), reads)]
    ds[idx[0]]  # warm-up: opens the files
    times = []
    for i in idx:
        t = time.perf_counter()
        ds[i]
        times.append(time.perf_counter() - t)
    return {
        "storage": storage,
        "cameras": [k.split(".")[-1] for k in cams],
        "max_abs_diff": round(float(diffs.max()), 4),
        "pixels_off_per_frame": round(float((diffs.max(axis=-1) > 0.1).sum() / len(diffs)), 1),
        "dataset_item_ms": round(statistics.median(times) * 1e3, 2),
        "disk_mb": round(sum(f.stat().st_size for f in root.rglob("*") if f.is_file()) / 1e6, 2),
        "record_s": round(record_s, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--task", default="PointMaze_Medium-v3", help="env task with an expert (default PointMaze_Medium-v3)"
    )
    p.add_argument("--cameras", default=None, help="views, comma-separated (default: the task's)")
    p.add_argument("--size", type=int, default=64, help="camera height and width (default 64)")
    p.add_argument("--episodes", type=int, default=10, help="episodes recorded per storage (default 10)")
    p.add_argument("--reads", type=int, default=200, help="timed dataset[i] calls per storage (default 200)")
    p.add_argument("--out", type=Path, default=None, help="default benchmarks/video_codecs_<task>.json")
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
    cfg_kwargs = {"obs_type": "pixels_agent_pos", "observation_height": args.size, "observation_width": args.size}
    if args.cameras:
        cfg_kwargs["cameras"] = [c.strip() for c in args.cameras.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for storage in STORAGES:
            row = measure(args.task, storage, Path(tmp), args.episodes, args.reads, cfg_kwargs)
            print(json.dumps(row), flush=True)
            rows.append(row)
            shutil.rmtree(Path(tmp) / storage)
    out = args.out or ROOT / "benchmarks" / f"video_codecs_{args.task}.json"
    out.write_text(json.dumps({"task": args.task, "size": args.size, "episodes": args.episodes, "reads": args.reads,
                               "machine": f"{platform.machine()}, {os.cpu_count()} cores, no GPU used",
                               "rows": rows}, indent=2) + "\n")  # fmt: skip
    print(f"-> {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

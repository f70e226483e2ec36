"""Measure every scripted expert's success over N seeds, and recording speed / dataset size.

    MUJOCO_GL=egl python scripts/measure_experts.py --seeds 100 --record-episodes 20 --out benchmarks/experts.json

Success is the last step's ``info["is_success"]`` (what the recorder keeps with --only-success); the
"any step" rate is what lerobot-eval reports. Recording speed is end to end (env + expert + LeRobot writer,
video encoding included), on whatever cores the machine has.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

TASKS = [
    "FetchReach-v4",
    "FetchPush-v4",
    "FetchPickAndPlace-v4",
    "PointMaze_UMaze-v3",
    "PointMaze_Medium-v3",
    "PointMaze_Large-v3",
    "PointMaze_Ring-v3",
]


def measure_success(task: str, n_seeds: int) -> dict:
    from lerobot_ddpm_head.envs.configs import config_for_task
    from lerobot_ddpm_head.experts import make_expert
    from lerobot_ddpm_head.recording.rollout import rollout

    cfg = config_for_task(task)
    env, exp = cfg.make(), make_expert(task)
    final, anyk, lengths, routes = [], [], [], Counter()
    t0, steps = time.perf_counter(), 0
    for s in range(n_seeds):
        ever, n = False, 0
        for step in rollout(env, exp, s):  # the recorder's rollout (no action noise); ends at the TimeLimit
            n += 1
            ever |= step.info["is_success"]
        steps += n
        final.append(bool(step.info["is_success"]))
        anyk.append(bool(ever))
        lengths.append(n)
        r = exp.info().get("route")
        if r is not None:
            routes[r if isinstance(r, str) else _ring_side(r)] += 1
    env.close()
    return {
        "task": task,
        "expert": exp.name,
        "seeds": n_seeds,
        "success_final": float(np.mean(final)),
        "success_any_step": float(np.mean(anyk)),
        "failed_seeds": [i for i, ok in enumerate(final) if not ok],
        "mean_length": float(np.mean(lengths)),
        "routes": dict(routes),
        "steps_per_s": steps / (time.perf_counter() - t0),
    }


def _ring_side(route) -> str:
    cols = {c for _, c in route}
    return "left" if 1 in cols and 3 not in cols else "right" if 3 in cols and 1 not in cols else "other"


def measure_recording(task: str, n_episodes: int, camera: bool) -> dict:
    from lerobot_ddpm_head.recording.recorder import RecordingSummary, record_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        s = RecordingSummary()
        t0 = time.perf_counter()
        record_dataset(
            task,
            n_episodes=n_episodes,
            root=root,
            obs_type="pixels_state" if camera else "state",
            summary=s,
            progress=False,
        )
        wall = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
    return {
        "task": task,
        "camera": camera,
        "episodes": s.saved,
        "frames": s.frames,
        "frames_per_s": s.frames / wall,
        "bytes": size,
        "bytes_per_frame": size / max(s.frames, 1),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--record-episodes", type=int, default=20)
    p.add_argument("--tasks", nargs="*", default=TASKS)
    p.add_argument("--out", default="benchmarks/experts.json")
    a = p.parse_args()
    out = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}, "success": [], "recording": []}
    for task in a.tasks:
        r = measure_success(task, a.seeds)
        print(json.dumps(r), flush=True)
        out["success"].append(r)
    for task in ("FetchPush-v4", "PointMaze_Ring-v3"):
        for camera in (False, True):
            r = measure_recording(task, a.record_episodes, camera)
            print(json.dumps(r), flush=True)
            out["recording"].append(r)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

"""What the ``pixels_agent_pos`` cameras see at reset: one PNG per task, the views side by side.

Built from the real env config (``config_for_task(task, obs_type="pixels_agent_pos")`` -> ``cfg.make()``), so
the picture is exactly the policy's input: each view at its recorded resolution, enlarged without smoothing
(``--scale``) and labelled with its name and its ``observation.images.<view>`` key.

    MUJOCO_GL=egl python scripts/camera_views.py                       # docs/images/camera_<task>.png
    MUJOCO_GL=egl python scripts/camera_views.py --tasks FetchReach-v4 --all-views --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

TASKS = ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "PointMaze_Medium-v3", "PointMaze_Ring-v3")


def views_at_reset(task: str, seed: int = 0, cameras=None, size: int | None = None) -> dict[str, np.ndarray]:
    """``{view: uint8 (H, W, 3)}`` of the task's env after ``reset(seed=seed)``."""
    from lerobot_ddpm_head.envs.configs import config_for_task

    kwargs = {"obs_type": "pixels_agent_pos", "cameras": cameras}
    if size is not None:
        kwargs.update(observation_height=size, observation_width=size)
    env = config_for_task(task, **kwargs).make()
    try:
        obs, _ = env.reset(seed=seed)
        return dict(obs["pixels"])
    finally:
        env.close()


def side_by_side(rows: list[dict[str, np.ndarray]], scale: int = 3, label: bool = True):
    """One image: a row per seed, a column per view, each enlarged ``scale`` times, names above the columns."""
    from PIL import Image, ImageDraw

    pad, head = 4, (14 if label else 0)
    names = list(rows[0])
    h, w = next(iter(rows[0].values())).shape[:2]
    cw, ch = w * scale, h * scale
    canvas = Image.new("RGB", (len(names) * (cw + pad) + pad, head + len(rows) * (ch + pad) + pad), "white")
    draw = ImageDraw.Draw(canvas)
    for c, name in enumerate(names):
        x = pad + c * (cw + pad)
        if label:
            draw.text((x, 2), f"{name}  (observation.images.{name}, {h}x{w})", fill="black")
        for r, frames in enumerate(rows):
            tile = Image.fromarray(frames[name]).resize((cw, ch), Image.NEAREST)
            canvas.paste(tile, (x, head + pad + r * (ch + pad)))
    return canvas


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="one row per reset seed (default 0)")
    p.add_argument("--cameras", default=None, help="comma-separated views (default: the task's views)")
    p.add_argument("--all-views", action="store_true", help="every view of the family (to choose among them)")
    p.add_argument("--size", type=int, default=None, help="camera height and width (default: the config's)")
    p.add_argument("--scale", type=int, default=3, help="enlargement in the picture (default 3)")
    p.add_argument("--out-dir", default="docs/images")
    args = p.parse_args(argv)

    from lerobot_ddpm_head.envs.families import family_of_task

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for task in args.tasks:
        cams = args.cameras.split(",") if args.cameras else None
        if args.all_views:
            cams = list(family_of_task(task).cameras)
        rows = [views_at_reset(task, seed, cams, args.size) for seed in args.seeds]
        path = out / f"camera_{task}.png"
        side_by_side(rows, args.scale).save(path)
        print(f"{task}: {', '.join(rows[0])} -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

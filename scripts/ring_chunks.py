"""Chunks a checkpoint plans from one ring-maze start observation: does it keep both routes?

    python scripts/ring_chunks.py CHECKPOINT [CHECKPOINT ...] [--chunks 100] [--out benchmarks/ring_chunks.png]

For each checkpoint (a lerobot-train `pretrained_model` folder) the env is built as the checkpoint was trained
(its `train_config.json`: state or camera observations), reset with evaluation seed 0, and `--chunks` chunks are
planned from that one observation (sampling noise seeded 0, 1, ...). Each chunk is classified by the sign of its
summed x action: left (Σx < −1), right (Σx > 1) or between (|Σx| ≤ 1, what averaging the two routes gives).
Prints and saves the table (JSON beside the picture) and the picture of the chunks' cumulative actions.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarking.evaluate import load_policy  # noqa: E402
from benchmarking.report import _plt, sample_chunks, start_batch  # noqa: E402

ENV_FIELDS = ("obs_type", "observation_height", "observation_width", "cameras")


def route_table(chunks: np.ndarray) -> dict:
    """Left / right / between shares and the spread of Σx over (n, steps, action_dim) chunks."""
    sx = chunks[:, :, 0].sum(axis=1)
    n = len(sx)
    return {
        "chunks": n,
        "left": round(float((sx < -1).mean()), 3),
        "right": round(float((sx > 1).mean()), 3),
        "between": round(float((np.abs(sx) <= 1).mean()), 3),
        "std_sum_x": round(float(sx.std()), 3),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--chunks", type=int, default=100)
    p.add_argument("--out", type=Path, default=Path("benchmarks/ring_chunks.png"))
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    rows, pictures = {}, {}
    for ckpt in args.checkpoints:
        train_cfg = json.loads((ckpt / "train_config.json").read_text())
        env = {k: train_cfg["env"][k] for k in ENV_FIELDS if train_cfg["env"].get(k) is not None}
        policy, pre, post = load_policy(ckpt)
        chunks = sample_chunks(policy, post, start_batch("PointMaze_Ring-v3", pre, **env), args.chunks)
        run = ckpt.parents[2] if ckpt.parents[2].name != "train" else ckpt.parents[3]  # <run>/[train/]checkpoints/…
        name = f"{run.name} ({env.get('obs_type', 'state')})"
        rows[name] = route_table(chunks) | {"checkpoint": str(ckpt)}
        pictures[name] = chunks
        print(name, json.dumps(rows[name]))
    plt = _plt()
    fig, axes = plt.subplots(1, len(pictures), figsize=(3.4 * len(pictures), 3.6), squeeze=False)
    for ax, (name, chunks) in zip(axes[0], pictures.items(), strict=True):
        for traj in np.cumsum(chunks, axis=1):  # cumulative action ≈ direction of travel (actions are forces)
            ax.plot(traj[:, 0], traj[:, 1], alpha=0.25, lw=1)
        r = rows[name]
        ax.set_title(f"{name}\nleft {r['left']:.0%}, right {r['right']:.0%}, between {r['between']:.0%}", fontsize=8)
        ax.scatter([0], [0], c="k", s=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("Σ action x")
    axes[0][0].set_ylabel("Σ action y")
    fig.suptitle(f"{args.chunks} chunks planned from the ring maze's start observation (seed 0)", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    args.out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

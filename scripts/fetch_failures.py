"""How a Fetch object policy's episodes end: the block and goal read from the simulator during lerobot-eval's rollouts.

A policy from pixels never sees the block's or the goal's coordinates, but the simulator knows them. This runs
LeRobot's own `rollout` (the loop `lerobot-eval` runs, seeded the same way: episode i of the evaluation uses
reset seed start_seed + i), records the gripper, block and goal positions after every step through its render
callback, and sorts each episode into one outcome:

* ``success``: the env reported success at some step (what `lerobot-eval` counts);
* ``never moved the block``: the block moved less than 1 cm;
* ``off the table``: the block fell below the table top;
* ``moved it, missed the goal``: the block was moved, and stayed on the table, but never onto the goal.

    MUJOCO_GL=egl python scripts/fetch_failures.py outputs/push/checkpoints/last/pretrained_model \\
        --config configs/FetchPush-v4-pixels.json --episodes 50 --out outputs/push/failures.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

MOVED = 0.01  # m: less than this and the block was never pushed
TABLE_TOP_Z = 0.40  # m: the block rests at z = 0.425 (its centre, 2.5 cm above the top)
OUTCOMES = ("success", "never moved the block", "off the table", "moved it, missed the goal")


def classify(gripper: np.ndarray, block: np.ndarray, goal: np.ndarray, success: bool) -> dict:
    """One episode's outcome and distances. gripper, block: (T, 3) positions after reset and each step; goal (3,)."""
    to_goal = np.linalg.norm(block[:, :2] - goal[:2], axis=1)  # (T,) in the table's plane
    moved = float(np.linalg.norm(block - block[0], axis=1).max())
    if success:
        outcome = OUTCOMES[0]
    elif moved < MOVED:
        outcome = OUTCOMES[1]
    elif block[:, 2].min() < TABLE_TOP_Z:
        outcome = OUTCOMES[2]
    else:
        outcome = OUTCOMES[3]
    return {
        "outcome": outcome,
        "start_to_goal_m": round(float(to_goal[0]), 4),
        "final_to_goal_m": round(float(to_goal[-1]), 4),
        "closest_to_goal_m": round(float(to_goal.min()), 4),
        "block_moved_m": round(moved, 4),
        "closest_gripper_to_block_m": round(float(np.linalg.norm(gripper - block, axis=1).min()), 4),
    }


def run(checkpoint: Path, config: Path, episodes: int, start_seed: int, batch_size: int) -> list[dict]:
    import torch
    from benchmarking.evaluate import make_evaluation
    from lerobot.envs import close_envs
    from lerobot.scripts.lerobot_eval import rollout

    torch.set_num_threads(1)
    env_fields = json.loads(config.read_text())["env"]
    fields = {k: v for k, v in env_fields.items() if k not in ("type", "task")}
    envs, env, policy, processors = make_evaluation(env_fields["task"], fields, checkpoint, start_seed, batch_size)
    rows = []
    for first in range(start_seed, start_seed + episodes, batch_size):
        track: list[list[tuple]] = []  # per step: per env (gripper, block, goal), from the upstream observation

        def record(vec_env, track=track):
            track.append([(r["observation"][:3].copy(), r["achieved_goal"].copy(), r["desired_goal"].copy())
                          for r in vec_env.call("raw_obs")])  # fmt: skip

        with torch.no_grad():
            out = rollout(
                env, policy, *processors, seeds=list(range(first, first + batch_size)), render_callback=record
            )
        done = out["done"].numpy()
        success = out["success"].numpy().any(axis=1)
        for i in range(batch_size):
            if first + i >= start_seed + episodes:
                break
            # LeRobot's vector envs reset in the step that ends an episode: that step's observation is the next one's
            last = int(done[i].argmax()) if done[i].any() else len(track) - 1
            steps = track[: last + 1]
            row = classify(np.array([s[i][0] for s in steps]), np.array([s[i][1] for s in steps]),
                           steps[0][i][2], bool(success[i]))  # fmt: skip
            rows.append({"seed": first + i, **row})
    close_envs(envs)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", type=Path, help="a lerobot-train checkpoint's pretrained_model directory")
    p.add_argument("--config", type=Path, required=True, help="the training config whose env to evaluate in")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--start-seed", type=int, default=1000, help="lerobot-eval's default seed")
    p.add_argument("--batch-size", type=int, default=10)
    p.add_argument("--out", type=Path, help="write the episodes and the counts as JSON")
    args = p.parse_args(argv)
    rows = run(args.checkpoint, args.config, args.episodes, args.start_seed, args.batch_size)
    counts = {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES}
    for r in rows:
        if r["outcome"] != OUTCOMES[0]:
            print(r)
    print(f"{len(rows)} episodes: " + ", ".join(f"{o} {n}" for o, n in counts.items()))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"checkpoint": str(args.checkpoint), "counts": counts, "episodes": rows}, indent=2)
        )
        print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

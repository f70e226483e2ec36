"""Evaluation as `lerobot-eval` does it, plus the ring maze's route of each episode.

`evaluate` builds the env, policy and processors the way `lerobot-eval` does (`make_env`,
`make_policy` from the checkpoint, `make_pre_post_processors` with the checkpoint's processors,
`make_env_pre_post_processors`) and calls LeRobot's own `eval_policy`, so success is lerobot-eval's
`pc_success` for the same seeds, seeded the way lerobot-eval seeds (see `run_evaluation`). Sampler overrides (`num_inference_steps`, `guidance_scale`, ...) are set
on the loaded config, the way `--policy.<field>=` would.

Run as a subprocess per evaluation (`python -m benchmarking.evaluate SPEC.json` from scripts/).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch


def load_policy(ckpt: Path, overrides: dict | None = None):
    """(policy, preprocessor, postprocessor) from a lerobot-train checkpoint, on the CPU, eval mode."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies import make_pre_post_processors
    from lerobot.policies.factory import get_policy_class

    import lerobot_ddpm_head  # noqa: F401

    cfg = PreTrainedConfig.from_pretrained(ckpt)
    cfg.device = "cpu"
    for k, v in (overrides or {}).items():
        setattr(cfg, k, v)
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg).eval()
    pre, post = make_pre_post_processors(
        cfg, pretrained_path=str(ckpt), preprocessor_overrides={"device_processor": {"device": "cpu"}}
    )
    return policy, pre, post


def env_config(task: str, **fields):
    """The env config of a task, with `fields` (e.g. obs_type, observation_height, cameras) as --env.<field>=."""
    from lerobot_ddpm_head.envs.configs import FetchEnvConfig, PointMazeEnvConfig

    return (PointMazeEnvConfig if task.startswith("PointMaze") else FetchEnvConfig)(task=task, **fields)


def ring_routes(episodes: dict, n: int) -> list[str]:
    """Which side of the ring's central pillar each episode passes: the median x while |y| < 0.5.

    `episodes` is eval_policy's `return_episode_data`: frames of all episodes, `observation.state` =
    (x, y, vx, vy) of the point mass. "none": the episode never crossed the pillar's row.
    """
    state, ep = episodes["observation.state"], episodes["episode_index"]
    routes = []
    for e in range(n):
        xy = state[ep == e][:, :2]
        near = xy[xy[:, 1].abs() < 0.5]
        if len(near) == 0:
            routes.append("none")
            continue
        x = float(near[:, 0].median())
        routes.append("left" if x < -0.4 else "right" if x > 0.4 else "middle")
    return routes


def make_evaluation(task: str, env_fields: dict, checkpoint: Path, start_seed: int = 1000, batch_size: int = 10,
                    overrides: dict | None = None, episode_length: int | None = None):  # fmt: skip
    """What `lerobot-eval` builds, in its order: `set_seed(start_seed)`, the vector env of `batch_size` envs,
    the policy and its processors, the env's processors. Returns (envs to close, env, policy,
    (env_preprocessor, env_postprocessor, preprocessor, postprocessor)) as `eval_policy`/`rollout` take them."""
    from lerobot.envs import make_env, make_env_pre_post_processors
    from lerobot.utils.random_utils import set_seed

    set_seed(start_seed)
    env_cfg = env_config(task, **env_fields)
    if episode_length:
        env_cfg.episode_length = episode_length
    envs = make_env(env_cfg, n_envs=batch_size)
    env = next(iter(next(iter(envs.values())).values()))
    policy, pre, post = load_policy(checkpoint, overrides)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy.config)
    return envs, env, policy, (env_pre, env_post, pre, post)


def run_evaluation(spec: dict) -> tuple[dict, dict]:
    """(result, eval_policy's info) for one evaluation spec, seeded and ordered as `lerobot-eval` does it.

    `lerobot-eval` calls `set_seed(cfg.seed)` before it makes the envs and the policy, and uses the same
    number as the first env seed; the policy's sampling noise then comes from that seeded global RNG, so
    two evaluations of one checkpoint give the same episodes. Spec keys: checkpoint, task, episodes,
    out, and optionally start_seed (1000, lerobot-eval's default seed), batch_size, overrides,
    episode_length, return_episode_data, env (env config fields, e.g. {"obs_type": "pixels_agent_pos"}).
    """
    from lerobot.envs import close_envs
    from lerobot.scripts.lerobot_eval import eval_policy

    torch.set_num_threads(1)
    start_seed = spec.get("start_seed", 1000)
    envs, env, policy, (env_pre, env_post, pre, post) = make_evaluation(
        spec["task"], spec.get("env", {}), Path(spec["checkpoint"]), start_seed, spec.get("batch_size", 10),
        spec.get("overrides"), spec.get("episode_length"),
    )  # fmt: skip
    routes = spec["task"].startswith("PointMaze_Ring")
    n = spec["episodes"]
    with torch.no_grad():
        info = eval_policy(
            env,
            policy,
            env_pre,
            env_post,
            pre,
            post,
            n_episodes=n,
            start_seed=start_seed,
            return_episode_data=routes or spec.get("return_episode_data", False),
        )
    close_envs(envs)
    successes = [bool(e["success"]) for e in info["per_episode"]][:n]
    result = {
        "success": float(np.mean(successes)),
        "episodes": len(successes),
        "start_seed": start_seed,
        "per_episode_success": successes,
        "overrides": spec.get("overrides", {}),
    }
    if routes:
        sides = ring_routes(info["episodes"], n)
        result["routes"] = {s: sides.count(s) for s in ("left", "right", "middle", "none")}
    return result, info


def evaluate(spec: dict) -> dict:
    """Evaluate one spec (see :func:`run_evaluation`) and write its result to spec["out"]."""
    result, _ = run_evaluation(spec)
    Path(spec["out"]).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    print(json.dumps(evaluate(json.loads(Path(sys.argv[1]).read_text()))))

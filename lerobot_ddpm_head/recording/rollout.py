"""One expert episode as a stream of steps: the recorder's rollout, apart from any dataset writing."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass
class Step:
    obs: dict  # the observation the action was chosen on
    action: np.ndarray  # the executed action: expert + noise, clipped to [-1, 1], float32
    reward: float
    done: bool  # terminated or truncated
    info: dict  # after the step (``info["is_success"]``)


def _expert_obs(env, obs: dict) -> dict:
    return {**obs, **env.get_wrapper_attr("state_obs")}


def rollout(env, expert, seed: int, *, action_noise: float = 0.0, record_noisy: bool = True) -> Iterator[Step]:
    """Reset ``env`` with ``seed`` and yield the expert's steps until the episode ends.

    With ``action_noise`` the env executes the expert's action plus Gaussian noise; the step yields that
    noisy action (``record_noisy``) or the expert's own clean action for the state the noise led to (DART,
    Laskey et al. 2017: the demonstrations then visit off-course states, each labelled with its correction).

    All randomness (the expert's choices, then the action noise) comes from ``default_rng(seed)``, so the
    same seed gives the same episode bit for bit. The expert reads the env's full state mapping
    (``state_obs``: agent_pos and environment_state) even when the observation recorded for the policy holds
    only images and proprioception (``pixels_agent_pos``).
    """
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    expert.reset(env, _expert_obs(env, obs), rng)
    while True:
        raw = expert.act(_expert_obs(env, obs))
        clean = np.clip(raw, -1.0, 1.0).astype(np.float32)
        action = clean
        if action_noise > 0:
            action = np.clip(raw + rng.normal(0.0, action_noise, size=raw.shape), -1.0, 1.0).astype(np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        done = bool(terminated or truncated)
        yield Step(obs, action if record_noisy else clean, reward, done, info)
        if done:
            return
        obs = next_obs

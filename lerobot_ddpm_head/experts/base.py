"""The scripted-expert interface (the registry of experts by task is the package, :mod:`lerobot_ddpm_head.experts`).

An expert is a small state machine over the *mapped* observation (``agent_pos``, ``environment_state``),
read through the task's named dims, so it sees exactly what a policy trained on the recording sees.
``reset(env, obs, rng)`` starts an episode (the env gives access to e.g. the maze layout),
``act(obs) -> float32 action``. All randomness comes from ``rng`` (seeded per episode by the recorder).
"""

from __future__ import annotations

import numpy as np


class NamedObs:
    """``obs["agent_pos"]``/``obs["environment_state"]`` read by dim name: ``n.vec(obs, "grip_x", "grip_y")``."""

    def __init__(self, spec):
        self._idx = {}
        for key, names in (("agent_pos", spec.state_names), ("environment_state", spec.env_state_names)):
            for i, name in enumerate(names):
                self._idx[name] = (key, i)

    def vec(self, obs, *names) -> np.ndarray:
        return np.array([obs[self._idx[n][0]][self._idx[n][1]] for n in names], dtype=np.float64)

    def xyz(self, obs, prefix) -> np.ndarray:
        return self.vec(obs, f"{prefix}_x", f"{prefix}_y", f"{prefix}_z")


class Expert:
    name = "expert"

    def reset(self, env, obs, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def act(self, obs) -> np.ndarray:
        raise NotImplementedError

    def info(self) -> dict:
        """Per-episode facts worth logging (e.g. which route was taken)."""
        return {}

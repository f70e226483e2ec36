"""One gym wrapper that turns any of our gymnasium-robotics envs into LeRobot's observation contract.

``{"agent_pos": float32, "environment_state": float32[, "pixels": uint8 (H, W, 3)]}`` (``state``,
``pixels_state``) or ``{"agent_pos": float32, "pixels": {view: uint8 (H, W, 3)}}`` (``pixels_agent_pos``: no
goal, no object poses), and ``info["is_success"]`` (bool) on every reset and step. The raw upstream
observation stays available as ``env.raw_obs`` and the full state mapping as ``env.state_obs`` (what the
scripted experts read, whatever the policy sees). Behaviour is added by wrapping, never by subclassing the
upstream env.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from lerobot_ddpm_head.envs.specs import Slice, TaskSpec

_EGL_HINT = (
    "headless MuJoCo rendering failed ({err}): install EGL (apt-get install libegl1 libgl1-mesa-dri) "
    "and set MUJOCO_GL=egl, or install libosmesa6 and set MUJOCO_GL=osmesa."
)


def _gather(raw, slices: tuple[Slice, ...]) -> np.ndarray:
    parts = []
    for s in slices:
        src = raw if s.source == "flat" else raw[s.source]
        parts.append(np.asarray(src, dtype=np.float64)[s.start : s.start + len(s.names)])
    return np.concatenate(parts).astype(np.float32)


def map_observation(raw, spec: TaskSpec) -> dict[str, np.ndarray]:
    """Upstream observation -> ``{"agent_pos", "environment_state"}`` (float32), by the task's named slices."""
    return {"agent_pos": _gather(raw, spec.agent_pos), "environment_state": _gather(raw, spec.environment_state)}


def find_renderer(env: gym.Env):
    """The MujocoRenderer of an upstream env (PointMaze keeps it on the inner ``point_env``)."""
    base = env.unwrapped
    for holder in (base, getattr(base, "point_env", None), getattr(base, "robot_env", None)):
        if holder is not None and getattr(holder, "mujoco_renderer", None) is not None:
            return holder.mujoco_renderer
    raise RuntimeError(f"{type(base).__name__} has no MuJoCo renderer: it cannot provide a camera.")


class LeRobotObservationWrapper(gym.Wrapper):
    """Map observations to ``agent_pos``/``environment_state``[/``pixels``] and report ``is_success``.

    Args:
        spec: the task's layout of named dims.
        success_fn: ``(raw_obs, info) -> bool`` for this family.
        camera: add ``pixels`` (the env must have been made with ``render_mode="rgb_array"``).
        views: a :class:`~lerobot_ddpm_head.envs.cameras.MultiViewRenderer`: ``pixels`` becomes its dict of
            views and ``environment_state`` leaves the observation (``pixels_agent_pos``).
        reset_options: merged into every ``reset(options=...)`` (e.g. PointMaze's fixed cells). Other
            option keys (such as LeRobot's rollout marker) are not passed to the upstream env.
        terminate_on_success: end the episode on the first successful step.
    """

    def __init__(
        self,
        env: gym.Env,
        spec: TaskSpec,
        success_fn: Callable,
        *,
        camera: bool = False,
        views=None,
        reset_options: dict | None = None,
        terminate_on_success: bool = False,
        task_description: str | None = None,
        upstream_option_keys: tuple[str, ...] = (),
    ):
        super().__init__(env)
        self.spec_ = spec
        self._success_fn = success_fn
        self.camera = camera
        self.views = views
        self._reset_options = dict(reset_options or {})
        self._option_keys = set(upstream_option_keys) | set(self._reset_options)
        self.terminate_on_success = terminate_on_success
        self.task = spec.task
        self.task_description = task_description or spec.task
        self.raw_obs = None
        self.state_obs = None
        spaces = {"agent_pos": gym.spaces.Box(-np.inf, np.inf, (len(spec.state_names),), np.float32)}
        if views is None:
            spaces["environment_state"] = gym.spaces.Box(-np.inf, np.inf, (len(spec.env_state_names),), np.float32)
        if camera:
            h, w = self._frame_shape()
            spaces["pixels"] = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
        if views is not None:
            box = gym.spaces.Box(0, 255, (views.height, views.width, 3), np.uint8)
            spaces["pixels"] = gym.spaces.Dict({name: box for name in views.names})
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

    def _frame_shape(self) -> tuple[int, int]:
        r = find_renderer(self.env)
        return r.height, r.width

    def render(self):
        try:
            return self.env.render()
        except Exception as err:  # noqa: BLE001  (turn GL failures into one actionable line)
            if "gl" in type(err).__name__.lower() or "gl" in str(err).lower() or "display" in str(err).lower():
                raise RuntimeError(_EGL_HINT.format(err=err)) from err
            raise

    def _observe(self, raw) -> dict:
        self.raw_obs = raw
        self.state_obs = map_observation(raw, self.spec_)
        if self.views is not None:
            try:
                pixels = self.views.render()
            except Exception as err:  # noqa: BLE001  (turn GL failures into one actionable line)
                raise RuntimeError(_EGL_HINT.format(err=err)) from err
            return {"agent_pos": self.state_obs["agent_pos"].copy(), "pixels": pixels}
        obs = dict(self.state_obs)
        if self.camera:
            obs["pixels"] = np.ascontiguousarray(self.render(), dtype=np.uint8)
        return obs

    def close(self):
        if self.views is not None:
            self.views.close()
            self.views = None
        super().close()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = {k: v for k, v in (options or {}).items() if k in self._option_keys}
        opts = {**self._reset_options, **opts}
        raw, info = self.env.reset(seed=seed, options=opts or None)
        info = dict(info)
        info["is_success"] = bool(self._success_fn(raw, info))
        return self._observe(raw), info

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        raw, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        success = bool(self._success_fn(raw, info))
        info["is_success"] = success
        if self.terminate_on_success and success:
            terminated = True
        return self._observe(raw), float(reward), bool(terminated), bool(truncated), info

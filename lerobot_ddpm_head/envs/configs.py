"""gymnasium-robotics tasks as LeRobot env types: ``--env.type=fetch|pointmaze|adroit|kitchen``.

Import-light: only LeRobot's config module and gymnasium's registry (which LeRobot imports anyway).
No mujoco, no gymnasium_robotics. Importing this module also registers our gym ids
(``ddpm_head/<task>``) with string entry points into :mod:`lerobot_ddpm_head.envs.factory`, so that
LeRobot's default ``EnvConfig.create_envs`` -> ``gym.make(cfg.gym_id, **cfg.gym_kwargs)`` builds our
wrapped env, in this process and in AsyncVectorEnv workers (which unpickle the config, hence import this).

Observation mapping (the LeRobot way): proprioception -> ``agent_pos`` (``observation.state``); object
poses and the goal -> ``environment_state`` (``observation.environment_state``); the optional camera ->
``pixels`` (``observation.image``). ``obs_type="pixels_agent_pos"`` (Fetch, PointMaze) gives images and
proprioception only -- no goal, no object poses: ``pixels`` is a dict of views, ``pixels/<view>`` ->
``observation.images.<view>``, chosen by ``cameras`` (default: the task's views in its family record).
Success is ``info["is_success"]`` for every family.

What a family *is* (tasks, spec, success rule, camera, reset options) lives in one record per family in
:mod:`lerobot_ddpm_head.envs.families`; a config class here adds only the family's own CLI fields.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGE, OBS_IMAGES, OBS_STATE

from lerobot_ddpm_head.envs import specs
from lerobot_ddpm_head.envs.families import (
    ADROIT,
    FAMILIES,
    FETCH,
    KITCHEN,
    POINTMAZE,
    EnvFamily,
    all_tasks,
)
from lerobot_ddpm_head.envs.mazes import resolve_layout

GYM_NAMESPACE = "ddpm_head"
OBS_TYPES = ("state", "pixels_state", "pixels_agent_pos")
_ENTRY_POINT = "lerobot_ddpm_head.envs.factory:make_robotics_env"


@dataclass
class _RoboticsEnvConfig(EnvConfig):
    """Shared fields of our four env types (not registered itself)."""

    task: str | None = None
    fps: int | None = None  # None: the task's control rate (Fetch 25, PointMaze 50, Adroit 100, Kitchen 12)
    episode_length: int | None = None  # None: the task's upstream TimeLimit
    # "state" (agent_pos + environment_state), "pixels_state" (+ one camera) or "pixels_agent_pos" (the views
    # in `cameras` + agent_pos; no goal, no object poses)
    obs_type: str = "state"
    observation_height: int = 96
    observation_width: int = 96
    camera_name: str | None = None  # pixels_state: a MuJoCo camera name; None: the family's first view
    cameras: list[str] | None = None  # pixels_agent_pos: view names (None: the task's default views)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    family = ""  # class attribute, set by subclasses: a key of families.FAMILIES

    def _spec(self) -> specs.TaskSpec:
        return self.env_family.spec(self.task, self.episode_length)

    def __post_init__(self):
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type={self.obs_type!r} is not supported: use one of {', '.join(OBS_TYPES)}.")
        if self.observation_height < 8 or self.observation_width < 8:
            raise ValueError(
                f"camera size {self.observation_height}x{self.observation_width} is too small: "
                f"use at least 8x8 (96x96 is the default)."
            )
        spec = self._spec()  # validates the task
        self._resolve_cameras()
        if self.fps is None:
            self.fps = spec.fps
        if self.episode_length is None:
            self.episode_length = spec.episode_length
        if self.episode_length < 1:
            raise ValueError(f"episode_length={self.episode_length} must be >= 1.")
        image = PolicyFeature(type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3))
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(spec.action_dim,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(spec.state_names),)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if self.obs_type != "pixels_agent_pos":
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(len(spec.env_state_names),))
            self.features_map.update({"environment_state": OBS_ENV_STATE, "pixels": OBS_IMAGE})
        if self.camera:
            self.features["pixels"] = image
        for name in self.cameras or ():
            self.features[f"pixels/{name}"] = image
            self.features_map[f"pixels/{name}"] = f"{OBS_IMAGES}.{name}"

    def _resolve_cameras(self) -> None:
        fam = self.env_family
        if self.obs_type != "pixels_agent_pos":
            if self.cameras is not None:
                raise ValueError(
                    f"cameras={self.cameras!r} applies to obs_type='pixels_agent_pos', not {self.obs_type!r}: "
                    f"drop it (pixels_state takes camera_name)."
                )
            return
        if not fam.pixel_cameras:
            offered = [f.name for f in FAMILIES.values() if f.pixel_cameras]
            raise ValueError(
                f"obs_type='pixels_agent_pos' is not offered for {fam.name}: use it with "
                f"{' or '.join(offered)}, or obs_type 'state' / 'pixels_state'."
            )
        self.cameras = list(fam.default_cameras(self.task) if self.cameras is None else self.cameras)
        fam.check_cameras(self.cameras)

    # ------------------------------------------------------------------ what LeRobot reads
    @property
    def env_family(self) -> EnvFamily:
        return FAMILIES[self.family]

    @property
    def camera(self) -> bool:
        return self.obs_type == "pixels_state"

    @property
    def spec(self) -> specs.TaskSpec:
        return self._spec()

    @property
    def package_name(self) -> str:
        # create_envs imports this if gym_id is missing from the registry; importing it registers our ids.
        return "lerobot_ddpm_head.envs.configs"

    @property
    def gym_id(self) -> str:
        return f"{GYM_NAMESPACE}/{self.task}"

    def _family_kwargs(self) -> dict:
        """The family's own gym kwargs (the keys of ``env_family.env_kwargs``), from this config's fields."""
        return {k: copy.copy(getattr(self, k)) for k in self.env_family.env_kwargs}

    @property
    def gym_kwargs(self) -> dict:
        return {
            "family": self.family,
            "task": self.task,
            "obs_type": self.obs_type,
            "width": self.observation_width,
            "height": self.observation_height,
            "camera_name": self.camera_name,
            "cameras": list(self.cameras) if self.cameras else None,
            "episode_length": self.episode_length,
            "max_episode_steps": self.episode_length,
            **self._family_kwargs(),
        }

    # ------------------------------------------------------------------ what the recorder writes
    def dataset_features(self, use_videos: bool = True) -> dict[str, dict]:
        """LeRobotDataset features matching :attr:`features` one to one (after LeRobot's renaming)."""
        spec = self.spec
        image = {
            "dtype": "video" if use_videos else "image",
            "shape": (self.observation_height, self.observation_width, 3),
            "names": ["height", "width", "channels"],
        }
        feats = {OBS_STATE: {"dtype": "float32", "shape": (len(spec.state_names),), "names": spec.state_names}}
        if self.obs_type != "pixels_agent_pos":
            feats[OBS_ENV_STATE] = {
                "dtype": "float32",
                "shape": (len(spec.env_state_names),),
                "names": spec.env_state_names,
            }
        feats[ACTION] = {"dtype": "float32", "shape": (spec.action_dim,), "names": spec.action_names}
        if self.camera:
            feats[OBS_IMAGE] = dict(image)
        for name in self.cameras or ():
            feats[f"{OBS_IMAGES}.{name}"] = dict(image)
        return feats

    def make(self, **overrides) -> gym.Env:
        """One wrapped env (not vectorised), as ``lerobot-eval`` would build it."""
        return gym.make(self.gym_id, disable_env_checker=True, **{**self.gym_kwargs, **overrides})


@EnvConfig.register_subclass(FETCH.name)
@dataclass
class FetchEnvConfig(_RoboticsEnvConfig):
    """FetchReach/Push/PickAndPlace/Slide-v4 (50 steps at 25 Hz, action = (dx, dy, dz, gripper))."""

    task: str | None = FETCH.default_task
    family = FETCH.name


@EnvConfig.register_subclass(POINTMAZE.name)
@dataclass
class PointMazeEnvConfig(_RoboticsEnvConfig):
    """PointMaze -v3 with ``continuing_task=False`` (the episode ends on success).

    ``task`` is one of the upstream mazes, ``PointMaze_Ring-v3`` (two equally short routes), or
    ``PointMaze_Custom-v3`` with ``maze_map`` (1 wall / 0 free), ``start_cell`` and ``goal_cell`` (row, col).
    """

    task: str | None = POINTMAZE.default_task
    maze_map: list[list[int]] | None = None
    start_cell: list[int] | None = None
    goal_cell: list[int] | None = None
    family = POINTMAZE.name

    def __post_init__(self):
        self.layout = resolve_layout(self.task, self.maze_map, self.start_cell, self.goal_cell)
        super().__post_init__()

    def _family_kwargs(self):  # the resolved layout (a named maze's fixed cells), not the raw fields
        lay = self.layout
        return {
            "maze_map": [list(r) for r in lay.maze_map],
            "start_cell": list(lay.start_cell) if lay.start_cell else None,
            "goal_cell": list(lay.goal_cell) if lay.goal_cell else None,
        }


@EnvConfig.register_subclass(ADROIT.name)
@dataclass
class AdroitEnvConfig(_RoboticsEnvConfig):
    """AdroitHand{Door,Hammer,Pen,Relocate}-v1 (no expert: bring Minari/D4RL data)."""

    task: str | None = ADROIT.default_task
    family = ADROIT.name


@EnvConfig.register_subclass(KITCHEN.name)
@dataclass
class KitchenEnvConfig(_RoboticsEnvConfig):
    """FrankaKitchen-v1; success = every task in ``tasks_to_complete`` completed (no expert)."""

    task: str | None = KITCHEN.default_task
    tasks_to_complete: list[str] = field(default_factory=lambda: list(KITCHEN.env_kwargs["tasks_to_complete"]))
    family = KITCHEN.name

    def __post_init__(self):
        unknown = [t for t in self.tasks_to_complete if t not in specs.KITCHEN_SUBTASKS]
        if unknown or not self.tasks_to_complete:
            raise ValueError(
                f"tasks_to_complete={self.tasks_to_complete!r}: each must be one of "
                f"{', '.join(specs.KITCHEN_SUBTASKS)} (at least one)."
            )
        super().__post_init__()


def config_for_task(task: str, **kwargs) -> _RoboticsEnvConfig:
    """The env config owning ``task`` (e.g. ``"FetchReach-v4"`` -> FetchEnvConfig)."""
    for fam in FAMILIES.values():
        if task in fam.tasks:
            return fam.config_cls(task=task, **kwargs)
    raise ValueError(f"Unknown task {task!r}: use one of {', '.join(all_tasks())}.")


def _register_gym_ids() -> None:
    for task in all_tasks():
        gym_id = f"{GYM_NAMESPACE}/{task}"
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=_ENTRY_POINT, disable_env_checker=True)


_register_gym_ids()

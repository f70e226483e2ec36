"""What each env family *is*, one record per ``--env.type`` (the way Gymnasium keeps an env in one EnvSpec).

An :class:`EnvFamily` holds the family's tasks, its spec builder (the named dims), its success rule, camera
views, reset options and own gym kwargs, and -- by lazy ``"module:attr"`` strings, so that this table stays
import-light -- its registered EnvConfig and its upstream env builder. The configs
(:mod:`~lerobot_ddpm_head.envs.configs`), the env factory (:mod:`~lerobot_ddpm_head.envs.factory`) and the
Minari importer read this table; none of them branches on a family name. Adding a family is one entry here,
one EnvConfig subclass (its own fields) and, if ``gym.make(spec.gym_id)`` is not enough, one builder.

Observation roles, per family: the TaskSpec splits an observation into proprioception (``agent_pos`` ->
``observation.state``: what the robot knows of itself) and task state (``environment_state`` ->
``observation.environment_state``: object poses and the goal). ``cameras`` names the family's viewpoints;
the first one is the ``pixels_state`` camera (``observation.image``). The ``pixels_agent_pos`` observation
(camera images plus proprioception) reads exactly these two things: ``spec.agent_pos`` for the state, and
one ``observation.images.<name>`` per chosen view (``pixel_cameras``/``task_cameras`` by default).

Pure Python: no mujoco, no gymnasium_robotics.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from lerobot_ddpm_head.envs import specs
from lerobot_ddpm_head.envs.mazes import CUSTOM_TASK, LAYOUTS, POINTMAZE_TASKS


def resolve(entry_point: str) -> Any:
    """``"package.module:attr"`` -> the attribute, importing the module only now."""
    module, _, attr = entry_point.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class CameraView:
    """One viewpoint: a camera of the MuJoCo model (``mujoco_camera``), a free camera (``free``: the
    renderer's ``default_cam_config`` -- lookat, distance, azimuth, elevation), or ``top_down``: straight
    down onto the arena, fitted to the extent of its walls (a maze of any size). None: the env's own view."""

    mujoco_camera: str | None = None
    free: Mapping[str, Any] | None = None
    top_down: bool = False


@dataclass(frozen=True)
class EnvFamily:
    name: str  # --env.type, TaskSpec.family and the dataset's robot_type
    tasks: tuple[str, ...]  # --env.task values; each is also the gym id ddpm_head/<task>
    default_task: str
    spec: Callable[[str, int | None], specs.TaskSpec]  # (task, episode_length) -> named dims; unknown task raises
    config_class: str  # "module:attr" of the registered EnvConfig
    build: str  # "module:attr": (spec, make_kwargs, **env_kwargs) -> (upstream env, reset options)
    success: Callable[[Any, dict, Mapping[str, Any]], bool]  # (raw obs, info, env_kwargs) -> success
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)  # the family's own gym kwargs -> default
    terminates_on_success: bool = False  # the episode ends exactly on success (a recorded termination = success)
    reset_option_keys: tuple[str, ...] = ()  # upstream reset(options=...) keys passed through by the wrapper
    cameras: Mapping[str, CameraView] = field(default_factory=lambda: {"default": CameraView()})
    # ^ view name -> CameraView; the first is the pixels_state camera (observation.image)
    pixel_cameras: tuple[str, ...] = ()  # pixels_agent_pos default views (); empty: that obs type is not offered
    task_cameras: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # task -> its own default views
    descriptions: Mapping[str, str] = field(default_factory=dict)  # task -> language instruction (else: task)
    from_minari: Callable[[str, Mapping[str, Any]], tuple[str, dict]] | None = None
    # ^ (env id, the Minari env spec's kwargs) -> (task, config kwargs); None: no config kwargs

    @property
    def config_cls(self) -> type:
        return resolve(self.config_class)

    @property
    def builder(self) -> Callable:
        return resolve(self.build)

    @property
    def default_view(self) -> CameraView:
        return next(iter(self.cameras.values()))

    def default_cameras(self, task: str) -> tuple[str, ...]:
        """The views a ``pixels_agent_pos`` observation of ``task`` shows when ``cameras`` is not given."""
        return self.task_cameras.get(task, self.pixel_cameras)

    def check_cameras(self, names) -> None:
        """One-line ValueError for an unknown, repeated or missing view name."""
        if not names:
            raise ValueError(f"cameras is empty: name at least one of {', '.join(self.cameras)}.")
        for name in names:
            if name not in self.cameras:
                raise ValueError(f"camera {name!r} is not a view of {self.name}: use one of {', '.join(self.cameras)}.")
        if len(set(names)) != len(names):
            raise ValueError(f"cameras={list(names)} names a view twice: name each view once.")

    def description(self, task: str) -> str:
        return self.descriptions.get(task, task)

    def resolve_env_kwargs(self, given: Mapping[str, Any]) -> dict[str, Any]:
        """The family's gym kwargs with defaults filled in (``None`` = not given)."""
        return {k: default if given.get(k) is None else given[k] for k, default in self.env_kwargs.items()}


# ---------------------------------------------------------------- success rules: (raw obs, info, env_kwargs)
def _fetch_success(raw, info, kw) -> bool:
    return float(info.get("is_success", 0.0)) > 0.5


def _info_success(raw, info, kw) -> bool:  # PointMaze and Adroit: info["success"]
    return bool(info.get("success", False))


def _kitchen_success(raw, info, kw) -> bool:
    return set(kw["tasks_to_complete"]) <= set(info.get("episode_task_completions", ()))


# ---------------------------------------------------------------- Minari env spec -> (task, config kwargs)
def _grid(maze_map) -> list[list[int]]:
    return [[1 if v in (1, "1") else 0 for v in row] for row in maze_map]


def _pointmaze_from_minari(env_id: str, kwargs: Mapping[str, Any]) -> tuple[str, dict]:
    """A named maze recorded with a different ``maze_map`` becomes the custom task with that map."""
    if env_id in LAYOUTS and "maze_map" in kwargs:
        grid = _grid(kwargs["maze_map"])
        if tuple(map(tuple, grid)) != LAYOUTS[env_id].maze_map:
            return CUSTOM_TASK, {"maze_map": grid}
    return env_id, {}


def _kitchen_from_minari(env_id: str, kwargs: Mapping[str, Any]) -> tuple[str, dict]:
    return env_id, ({"tasks_to_complete": list(kwargs["tasks_to_complete"])} if "tasks_to_complete" in kwargs else {})


_CONFIGS = "lerobot_ddpm_head.envs.configs"
_FETCH_WORKSPACE = [1.34, 0.75, 0.46]  # the table centre under the gripper's start, a little above the table
_FACTORY = "lerobot_ddpm_head.envs.factory"

FETCH = EnvFamily(
    name="fetch",
    tasks=specs.FETCH_TASKS,
    default_task="FetchPush-v4",
    spec=specs.fetch_spec,
    config_class=f"{_CONFIGS}:FetchEnvConfig",
    build=f"{_FACTORY}:make_upstream",
    success=_fetch_success,
    # Free cameras around the table (the upstream default makes the block a few pixels at 96 px). "wide" is the
    # pixels_state camera (the whole table); "front", "side" and "top" frame the workspace closely (objects and
    # goals within 0.15 m of the table centre, Reach's goal up to 0.15 m above the gripper's start): a pair of
    # them gives depth, and what the gripper hides from one view the other shows.
    cameras={
        "wide": CameraView(free={"lookat": [1.3, 0.75, 0.45], "distance": 1.1, "azimuth": 180.0, "elevation": -40.0}),
        "front": CameraView(free={"lookat": _FETCH_WORKSPACE, "distance": 0.75, "azimuth": 180.0, "elevation": -40.0}),
        "side": CameraView(free={"lookat": _FETCH_WORKSPACE, "distance": 0.75, "azimuth": 90.0, "elevation": -35.0}),
        "top": CameraView(free={"lookat": [1.34, 0.75, 0.42], "distance": 0.9, "azimuth": 90.0, "elevation": -65.0}),
        # PickAndPlace's goal can float up to 0.45 m above the table: a side view framed taller
        "side_tall": CameraView(
            free={"lookat": [1.34, 0.75, 0.6], "distance": 1.0, "azimuth": 90.0, "elevation": -25.0}
        ),
    },
    pixel_cameras=("front", "side"),
    # Slide's goal lies up to 0.3 m beyond the close frame; PickAndPlace's goal up to 0.45 m above the table
    task_cameras={"FetchSlide-v4": ("wide", "side"), "FetchPickAndPlace-v4": ("wide", "side_tall")},
    descriptions={
        "FetchReach-v4": "Move the gripper to the red target.",
        "FetchPush-v4": "Push the block to the red target.",
        "FetchPickAndPlace-v4": "Pick up the block and place it at the red target.",
        "FetchSlide-v4": "Slide the puck to the red target.",
    },
)
POINTMAZE = EnvFamily(
    name="pointmaze",
    tasks=POINTMAZE_TASKS,
    default_task="PointMaze_UMaze-v3",
    spec=specs.pointmaze_spec,
    config_class=f"{_CONFIGS}:PointMazeEnvConfig",
    build=f"{_FACTORY}:make_pointmaze",
    success=_info_success,
    env_kwargs={"maze_map": None, "start_cell": None, "goal_cell": None},
    terminates_on_success=True,  # continuing_task=False; is_success and termination are kept together
    reset_option_keys=("reset_cell", "goal_cell"),
    # "default": the upstream oblique view (pixels_state); "top": straight down, fitted to the maze's walls.
    cameras={"default": CameraView(), "top": CameraView(top_down=True)},
    pixel_cameras=("top",),
    descriptions={"PointMaze_Ring-v3": "Drive the ball around the pillar to the goal."},
    from_minari=_pointmaze_from_minari,
)
ADROIT = EnvFamily(
    name="adroit",
    tasks=specs.ADROIT_TASKS,
    default_task="AdroitHandDoor-v1",
    spec=specs.adroit_spec,
    config_class=f"{_CONFIGS}:AdroitEnvConfig",
    build=f"{_FACTORY}:make_upstream",
    success=_info_success,
)
KITCHEN = EnvFamily(
    name="kitchen",
    tasks=specs.KITCHEN_TASKS,
    default_task="FrankaKitchen-v1",
    spec=specs.kitchen_spec,
    config_class=f"{_CONFIGS}:KitchenEnvConfig",
    build=f"{_FACTORY}:make_kitchen",
    success=_kitchen_success,
    env_kwargs={"tasks_to_complete": specs.KITCHEN_DEFAULT_TASKS},
    from_minari=_kitchen_from_minari,
)

FAMILIES: dict[str, EnvFamily] = {f.name: f for f in (FETCH, POINTMAZE, ADROIT, KITCHEN)}


def get_family(name: str) -> EnvFamily:
    if name not in FAMILIES:
        raise ValueError(f"Unknown env family {name!r}: use {', '.join(FAMILIES)}.")
    return FAMILIES[name]


def family_of_task(task: str) -> EnvFamily | None:
    """The family owning ``task`` (``"FetchReach-v4"`` -> FETCH), or None."""
    return next((f for f in FAMILIES.values() if task in f.tasks), None)


def all_tasks() -> list[str]:
    return [t for f in FAMILIES.values() for t in f.tasks]

"""Static, import-light description of every task we expose: ids, fps, lengths and named dims.

Pure Python (no mujoco, no gymnasium-robotics): the EnvConfigs, the wrappers, the recorder and the
Minari importer all read the observation layout from here, so the features a config declares and the
features a dataset holds cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Slice:
    """A named, contiguous run of dims in a flat source vector: ``source[start:start + len(names)]``."""

    source: str  # key of the raw observation dict ("observation", "desired_goal", "flat")
    start: int
    names: tuple[str, ...]


@dataclass(frozen=True)
class TaskSpec:
    family: str  # "fetch" | "pointmaze" | "adroit" | "kitchen"
    task: str  # the name users pass as --env.task
    gym_id: str  # the upstream gymnasium-robotics id
    fps: int
    episode_length: int
    action_dim: int
    agent_pos: tuple[Slice, ...]  # proprioception -> observation.state
    environment_state: tuple[Slice, ...]  # task state (objects, goal) -> observation.environment_state
    action_labels: tuple[str, ...] = ()  # empty: a0, a1, ...

    @property
    def state_names(self) -> list[str]:
        return [n for s in self.agent_pos for n in s.names]

    @property
    def env_state_names(self) -> list[str]:
        return [n for s in self.environment_state for n in s.names]

    @property
    def action_names(self) -> list[str]:
        return list(self.action_labels) or [f"a{i}" for i in range(self.action_dim)]


def _xyz(prefix: str) -> tuple[str, ...]:
    return (f"{prefix}_x", f"{prefix}_y", f"{prefix}_z")


# ---------------------------------------------------------------- Fetch (obs layout of fetch/fetch_env.py)
# Reach "observation" (10): grip_pos 0:3, gripper_state 3:5, grip_velp 5:8, gripper_vel 8:10.
# Object tasks "observation" (25): grip_pos 0:3, object_pos 3:6, object_rel_pos 6:9, gripper_state 9:11,
# object_rot 11:14, object_velp 14:17, object_velr 17:20, grip_velp 20:23, gripper_vel 23:25.
_GRIPPER = ("finger_r", "finger_l")
_GRIPPER_VEL = ("finger_r_vel", "finger_l_vel")
_FETCH_REACH_AGENT = (Slice("observation", 0, _xyz("grip") + _GRIPPER + _xyz("grip_vel") + _GRIPPER_VEL),)
_FETCH_OBJ_AGENT = (
    Slice("observation", 0, _xyz("grip")),
    Slice("observation", 9, _GRIPPER),
    Slice("observation", 20, _xyz("grip_vel") + _GRIPPER_VEL),
)
_FETCH_OBJ_ENV = (
    Slice("observation", 3, _xyz("object")),
    Slice("observation", 11, ("object_rot_a", "object_rot_b", "object_rot_c")),
    Slice("observation", 14, _xyz("object_vel") + ("object_avel_a", "object_avel_b", "object_avel_c")),
    Slice("desired_goal", 0, _xyz("goal")),
)

FETCH_TASKS = ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4")

# ---------------------------------------------------------------- PointMaze
POINTMAZE_BUILTIN = ("PointMaze_UMaze-v3", "PointMaze_Open-v3", "PointMaze_Medium-v3", "PointMaze_Large-v3")
_PM_AGENT = (Slice("observation", 0, ("x", "y", "vx", "vy")),)
_PM_ENV = (Slice("desired_goal", 0, ("goal_x", "goal_y")),)

# ---------------------------------------------------------------- Adroit (flat Box obs, see adroit_*.py _get_obs)
ADROIT_TASKS = ("AdroitHandDoor-v1", "AdroitHandHammer-v1", "AdroitHandPen-v1", "AdroitHandRelocate-v1")
_ADROIT = {
    # task: (action_dim, n_hand_qpos, env names)
    "AdroitHandDoor-v1": (
        28,
        27,
        ("latch", "door_hinge") + _xyz("palm") + _xyz("handle") + _xyz("palm_minus_handle") + ("door_open",),
    ),
    "AdroitHandHammer-v1": (
        26,
        27,
        tuple(f"obj_qvel_{i}" for i in range(6))
        + _xyz("palm")
        + _xyz("hammer")
        + ("hammer_rot_a", "hammer_rot_b", "hammer_rot_c")
        + _xyz("nail")
        + ("nail_impact",),
    ),
    "AdroitHandPen-v1": (
        24,
        24,
        _xyz("pen")
        + tuple(f"pen_vel_{i}" for i in range(6))
        + _xyz("pen_orien")
        + _xyz("goal_orien")
        + _xyz("pen_minus_goal")
        + _xyz("orien_minus_goal"),
    ),
    "AdroitHandRelocate-v1": (30, 30, _xyz("palm_minus_obj") + _xyz("palm_minus_target") + _xyz("obj_minus_target")),
}

# ---------------------------------------------------------------- Franka Kitchen
KITCHEN_TASKS = ("FrankaKitchen-v1",)
KITCHEN_SUBTASKS = (
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "microwave",
    "kettle",
)
KITCHEN_DEFAULT_TASKS = ("microwave", "kettle", "light switch", "slide cabinet")  # --env.tasks_to_complete
_KITCHEN_AGENT = (
    Slice("observation", 0, tuple(f"robot_qpos_{i}" for i in range(9)) + tuple(f"robot_qvel_{i}" for i in range(9))),
)
_KITCHEN_ENV = (
    Slice("observation", 18, tuple(f"obj_qpos_{i}" for i in range(21)) + tuple(f"obj_qvel_{i}" for i in range(20))),
)


def fetch_spec(task: str, episode_length: int | None = None) -> TaskSpec:
    if task not in FETCH_TASKS:
        raise ValueError(f"Unknown fetch task {task!r}: use one of {', '.join(FETCH_TASKS)}.")
    reach = task == "FetchReach-v4"
    return TaskSpec(
        family="fetch",
        task=task,
        gym_id=task,
        fps=25,
        episode_length=episode_length or 50,
        action_dim=4,
        agent_pos=_FETCH_REACH_AGENT if reach else _FETCH_OBJ_AGENT,
        environment_state=(Slice("desired_goal", 0, _xyz("goal")),) if reach else _FETCH_OBJ_ENV,
        action_labels=("dx", "dy", "dz", "gripper"),
    )


def pointmaze_spec(task: str, episode_length: int | None = None) -> TaskSpec:
    from lerobot_ddpm_head.envs.mazes import (  # mazes imports this module
        POINTMAZE_TASKS,
        resolve_layout,
    )

    if task not in POINTMAZE_TASKS:
        resolve_layout(task)  # raises the one-line "Unknown pointmaze task" error
    # Custom layouts are all run through PointMaze_UMaze-v3's entry point with `maze_map=` overridden.
    gym_id = task if task in POINTMAZE_BUILTIN else "PointMaze_UMaze-v3"
    default_len = {
        "PointMaze_UMaze-v3": 300,
        "PointMaze_Open-v3": 300,
        "PointMaze_Medium-v3": 600,
        "PointMaze_Large-v3": 800,
    }.get(task, 300)
    return TaskSpec(
        family="pointmaze",
        task=task,
        gym_id=gym_id,
        fps=50,
        episode_length=episode_length or default_len,
        action_dim=2,
        agent_pos=_PM_AGENT,
        environment_state=_PM_ENV,
        action_labels=("fx", "fy"),
    )


def adroit_spec(task: str, episode_length: int | None = None) -> TaskSpec:
    if task not in _ADROIT:
        raise ValueError(f"Unknown adroit task {task!r}: use one of {', '.join(ADROIT_TASKS)}.")
    action_dim, n_hand, env_names = _ADROIT[task]
    return TaskSpec(
        family="adroit",
        task=task,
        gym_id=task,
        fps=100,
        episode_length=episode_length or 200,
        action_dim=action_dim,
        agent_pos=(Slice("flat", 0, tuple(f"hand_qpos_{i}" for i in range(n_hand))),),
        environment_state=(Slice("flat", n_hand, env_names),),
    )


def kitchen_spec(task: str, episode_length: int | None = None) -> TaskSpec:
    if task not in KITCHEN_TASKS:
        raise ValueError(f"Unknown kitchen task {task!r}: use FrankaKitchen-v1.")
    return TaskSpec(
        family="kitchen",
        task=task,
        gym_id=task,
        fps=12,
        episode_length=episode_length or 280,
        action_dim=9,
        agent_pos=_KITCHEN_AGENT,
        environment_state=_KITCHEN_ENV,
    )

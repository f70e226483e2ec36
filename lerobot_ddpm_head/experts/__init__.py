"""Scripted experts for FetchReach/Push/PickAndPlace and every PointMaze layout, and their registry by task.

The registry sits here, above the experts it registers (``base`` knows no subclass). Experts are plain
numpy state machines, so importing them stays light (no mujoco).
"""

from lerobot_ddpm_head.envs.mazes import POINTMAZE_TASKS
from lerobot_ddpm_head.experts.base import Expert, NamedObs
from lerobot_ddpm_head.experts.fetch import (
    FetchPickAndPlaceExpert,
    FetchPushExpert,
    FetchReachExpert,
)
from lerobot_ddpm_head.experts.pointmaze import PointMazeExpert

EXPERTS: dict[str, type[Expert]] = {
    "FetchReach-v4": FetchReachExpert,
    "FetchPush-v4": FetchPushExpert,
    "FetchPickAndPlace-v4": FetchPickAndPlaceExpert,
    **{task: PointMazeExpert for task in POINTMAZE_TASKS},
}


def expert_tasks() -> list[str]:
    """The tasks that have a scripted expert, in registry order."""
    return list(EXPERTS)


def make_expert(task: str, **kwargs) -> Expert:
    """The scripted expert for ``task``; a one-line error names the tasks that have one."""
    if task not in EXPERTS:
        raise ValueError(
            f"No scripted expert for task {task!r}: experts exist for {', '.join(EXPERTS)}; "
            f"for other tasks bring data (ddpm-head-import-minari)."
        )
    return EXPERTS[task](**kwargs)


__all__ = ["EXPERTS", "Expert", "NamedObs", "expert_tasks", "make_expert"]

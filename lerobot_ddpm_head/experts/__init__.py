"""Scripted experts for FetchReach/Push/PickAndPlace and every PointMaze layout."""

from lerobot_ddpm_head.experts.base import Expert, expert_tasks, make_expert

__all__ = ["Expert", "expert_tasks", "make_expert"]

"""gymnasium-robotics environments as LeRobot env types (see :mod:`lerobot_ddpm_head.envs.configs`).

What each family is lives in one table (:mod:`lerobot_ddpm_head.envs.families`). Kept import-light: the
configs and the table are imported here; wrappers and the env factory (mujoco, gymnasium_robotics) only
when an env is built.
"""

from lerobot_ddpm_head.envs.configs import (
    AdroitEnvConfig,
    FetchEnvConfig,
    KitchenEnvConfig,
    PointMazeEnvConfig,
    config_for_task,
)
from lerobot_ddpm_head.envs.families import FAMILIES, EnvFamily

__all__ = [
    "FAMILIES",
    "AdroitEnvConfig",
    "EnvFamily",
    "FetchEnvConfig",
    "KitchenEnvConfig",
    "PointMazeEnvConfig",
    "config_for_task",
]

"""gymnasium-robotics environments as LeRobot env types (see :mod:`lerobot_ddpm_head.envs.configs`).

Kept import-light: the configs are imported here; wrappers and the env factory (mujoco,
gymnasium_robotics) only when an env is built.
"""

from lerobot_ddpm_head.envs.configs import (
    AdroitEnvConfig,
    FetchEnvConfig,
    KitchenEnvConfig,
    PointMazeEnvConfig,
    config_for_task,
)

__all__ = ["FetchEnvConfig", "PointMazeEnvConfig", "AdroitEnvConfig", "KitchenEnvConfig", "config_for_task"]

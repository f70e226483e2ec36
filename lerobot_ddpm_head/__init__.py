"""lerobot_ddpm_head: a from-scratch DDPM/DDIM diffusion action head for LeRobot.

Importing this package registers, with LeRobot's config registries:
  * the policy type ``ddpm_head`` (:class:`DdpmHeadConfig`), and
  * the gymnasium-robotics env types ``fetch``, ``pointmaze``, ``adroit`` and ``kitchen``.

It stays light: no mujoco, no rendering, no dataset libraries are imported until they are used.
"""

from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig
from lerobot_ddpm_head.envs.configs import (  # noqa: F401  (registers the env types)
    AdroitEnvConfig,
    FetchEnvConfig,
    KitchenEnvConfig,
    PointMazeEnvConfig,
)

__all__ = ["DdpmHeadConfig", "FetchEnvConfig", "PointMazeEnvConfig", "AdroitEnvConfig", "KitchenEnvConfig"]
__version__ = "0.1.0"

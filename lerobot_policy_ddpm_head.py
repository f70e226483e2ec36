"""Discovery shim: LeRobot imports the module named like our distribution, `lerobot_policy_ddpm_head`.

Importing it imports `lerobot_ddpm_head`, which registers the `ddpm_head` policy type and the
gymnasium-robotics env types with LeRobot's config registries.
"""

from lerobot_ddpm_head import *  # noqa: F401,F403

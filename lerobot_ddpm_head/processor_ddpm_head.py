"""Pre- and post-processors of ``ddpm_head``: LeRobot's own steps, nothing rewritten.

Pre:  rename → add batch dim → device → normalise (STATE/ENV/ACTION: MIN_MAX to [-1, 1], VISUAL: MEAN_STD)
Post: unnormalise the action → CPU

They are saved next to the weights (``policy_preprocessor.json`` / ``policy_postprocessor.json`` and the
stats as safetensors) by ``lerobot-train``, and loaded back by ``lerobot-eval --policy.path=...``.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig


def make_ddpm_head_pre_post_processors(
    config: DdpmHeadConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The (preprocessor, postprocessor) pair LeRobot's factory finds by the name ``make_<type>_pre_post_processors``."""
    return make_default_pre_post_processors(config, dataset_stats)

"""LeRobot finds ddpm_head by itself, in a fresh process, the way its CLI does."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import distribution

FRESH_PROCESS = r"""
import json, sys
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
from lerobot.configs import PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
import torch

cfg = PreTrainedConfig.get_choice_class("ddpm_head")(device="cpu")
cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (4,))}
cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
stats = {"observation.state": {"min": torch.zeros(4), "max": torch.ones(4)},
         "action": {"min": -torch.ones(2), "max": torch.ones(2)}}
pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
policy_cls = get_policy_class("ddpm_head")
policy = policy_cls(cfg)
out = pre({"observation.state": torch.full((4,), 0.5)})
print(json.dumps({
    "config": f"{type(cfg).__module__}.{type(cfg).__name__}",
    "policy": f"{policy_cls.__module__}.{policy_cls.__name__}",
    "pre_steps": [type(s).__name__ for s in pre.steps],
    "post_steps": [type(s).__name__ for s in post.steps],
    "normalised_state": out["observation.state"].tolist(),
    "heavy_modules": sorted(m for m in ("mujoco", "gymnasium_robotics", "minari") if m in sys.modules),
}))
"""


def _run(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_distribution_name_is_what_lerobot_discovers():
    # LeRobot imports distributions whose metadata Name starts with `lerobot_policy_`, verbatim, as a module.
    assert distribution("lerobot_policy_ddpm_head").metadata["Name"] == "lerobot_policy_ddpm_head"


def test_factory_resolves_ddpm_head_in_a_fresh_process():
    got = _run(FRESH_PROCESS)
    assert got["config"] == "lerobot_ddpm_head.configuration_ddpm_head.DdpmHeadConfig"
    assert got["policy"] == "lerobot_ddpm_head.modeling_ddpm_head.DdpmHeadPolicy"
    assert got["pre_steps"] == [
        "RenameObservationsProcessorStep", "AddBatchDimensionProcessorStep", "DeviceProcessorStep", "NormalizerProcessorStep",
    ]  # fmt: skip
    assert got["post_steps"] == ["UnnormalizerProcessorStep", "DeviceProcessorStep"]
    assert got["normalised_state"] == [[0.0, 0.0, 0.0, 0.0]]  # MIN_MAX: 0.5 in [0, 1] -> 0 in [-1, 1]
    assert got["heavy_modules"] == []  # the plugin import stays light


def test_importing_the_package_stays_light():
    """Our import adds no heavy module to what LeRobot's own config modules already import.

    (lerobot.configs itself imports diffusers and torchvision when they are installed, as here with the
    test extra; that is LeRobot's choice, not ours, so it is the baseline.)"""
    got = _run(
        "import json, sys\n"
        "import lerobot.configs, lerobot.optim, lerobot.envs.configs\n"
        "before = set(sys.modules)\n"
        "import lerobot_ddpm_head\n"
        "new = set(sys.modules) - before\n"
        "heavy = ('mujoco', 'gymnasium', 'gymnasium_robotics', 'diffusers', 'minari', 'torchvision', 'cv2', 'av', "
        "'lerobot_ddpm_head.modeling_ddpm_head', 'lerobot_ddpm_head.vision')\n"
        "print(json.dumps({'heavy_modules': sorted(m for m in new if m.split('.')[0] in heavy or m in heavy)}))"
    )
    assert got["heavy_modules"] == []

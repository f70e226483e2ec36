"""Properties of the config validator, over drawn configs (hypothesis):

1. every config it accepts builds a policy that trains a step (finite loss, finite gradients) and samples
   finite actions of the right shape, through `predict_action_chunk` and `select_action`;
2. every config it refuses is refused with a one-line ValueError that names a config field in backticks,
   raised by the validator itself, never another exception type from deep inside.

Networks are tiny and example counts modest: the whole file runs in well under a minute on one core.
"""

from __future__ import annotations

import dataclasses
import math
import re
import traceback
from pathlib import Path

import pytest
import torch
from helpers import make_batch, make_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lerobot_ddpm_head import DdpmHeadConfig
from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy
from lerobot_ddpm_head.samplers import DdpmVariance
from lerobot_ddpm_head.schedule import BetaSchedule, PredictionType, TimestepSpacing

FIELDS = {f.name for f in dataclasses.fields(DdpmHeadConfig)}
PACKAGE = Path(DdpmHeadConfig.__module__.replace(".", "/")).parent.name  # "lerobot_ddpm_head"
SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def values(enum_cls) -> list[str]:
    return [m.value for m in enum_cls]


@st.composite
def valid_configs(draw) -> dict:
    """Keyword arguments of a config that the validator accepts, spanning every sampler/guidance/network option."""
    T = draw(st.integers(1, 60))
    n_obs = draw(st.integers(1, 3))
    kw = dict(
        beta_schedule=draw(st.sampled_from([*values(BetaSchedule), "cosine"])),
        prediction_type=draw(st.sampled_from(values(PredictionType))),
        timestep_spacing=draw(st.sampled_from(values(TimestepSpacing))),
        num_train_timesteps=T,
        num_inference_steps=draw(st.none() | st.integers(1, T)),
        noise_scheduler_type=draw(st.sampled_from(["DDPM", "DDIM"])),
        eta=draw(st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0)),
        ddpm_variance=draw(st.sampled_from(values(DdpmVariance))),
        beta_start=draw(st.floats(1e-5, 1e-3)),
        beta_end=draw(st.floats(5e-3, 0.2)),
        clip_sample=draw(st.booleans()),
        clip_sample_range=draw(st.floats(0.1, 3.0)),
        condition_dropout_prob=draw(st.sampled_from([0.0, 0.1]) | st.floats(0.0, 0.95)),
        guidance_condition=draw(st.sampled_from(["observation", "goal"])),
        n_obs_steps=n_obs,
        noise_samples_per_item=draw(st.integers(1, 2)),
        diffusion_step_embed_dim=draw(st.sampled_from([8, 16])),
    )
    kw["guidance_scale"] = (
        1.0 if kw["condition_dropout_prob"] == 0 else draw(st.sampled_from([1.0, 3.0]) | st.floats(0, 5))
    )
    if draw(st.sampled_from(["mlp", "unet"])) == "unet":
        n_groups = draw(st.sampled_from([1, 2, 4]))
        down_dims = tuple(n_groups * draw(st.integers(1, 4)) for _ in range(draw(st.integers(1, 3))))
        factor = 2 ** (len(down_dims) - 1)
        horizon = factor * draw(st.integers(max(1, math.ceil(n_obs / factor)), max(1, 12 // factor)))
        kw.update(
            denoiser_type="unet", down_dims=down_dims, n_groups=n_groups, kernel_size=draw(st.sampled_from([1, 3, 5]))
        )
    else:
        horizon = draw(st.integers(n_obs, 12))
        kw.update(
            denoiser_type="mlp", mlp_hidden_dim=draw(st.sampled_from([8, 16])), mlp_num_blocks=draw(st.integers(1, 2))
        )
    kw["horizon"] = horizon
    kw["n_action_steps"] = draw(st.integers(1, horizon - n_obs + 1))
    return kw


@settings(max_examples=30, **SETTINGS)
@given(kw=valid_configs(), batch_size=st.integers(1, 3))
def test_every_accepted_config_trains_a_step_and_samples_finite_actions_of_the_right_shape(kw, batch_size):
    torch.manual_seed(0)
    cfg = make_config(**kw)
    policy = DdpmHeadPolicy(cfg)
    loss, info = policy.forward(make_batch(cfg, batch_size=batch_size))
    assert loss.ndim == 0 and bool(torch.isfinite(loss)), (loss, info)
    loss.backward()
    grads = [p.grad for p in policy.model.parameters() if p.grad is not None]
    assert grads and all(bool(torch.isfinite(g).all()) for g in grads)

    policy.eval()
    chunk = policy.predict_action_chunk(make_batch(cfg, batch_size=batch_size))
    assert chunk.shape == (batch_size, cfg.n_action_steps, 2) and bool(torch.isfinite(chunk).all())
    if cfg.clip_sample:
        assert float(chunk.abs().max()) <= cfg.clip_sample_range * (1 + 1e-5) + 1e-6
    obs = {"observation.state": torch.randn(batch_size, 4), "observation.environment_state": torch.randn(batch_size, 2)}
    action = policy.select_action(obs)
    assert action.shape == (batch_size, 2) and bool(torch.isfinite(action).all())


# ---------------------------------------------------------------------------- refusals
ints = st.integers(-3, 300)
floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 1.0, -1.0, 0.5, 1.5])
names = st.text(max_size=12)
shapes = st.none() | st.tuples() | st.tuples(ints, ints) | st.tuples(ints, ints, ints)

# Each field with values of its declared type, most of them invalid.
ARBITRARY = {
    "n_obs_steps": ints,
    "horizon": ints,
    "n_action_steps": ints,
    "num_train_timesteps": ints,
    "noise_samples_per_item": ints,
    "num_inference_steps": st.none() | ints,
    "drop_n_last_frames": st.none() | ints,
    "beta_schedule": names | st.sampled_from([*values(BetaSchedule), "cosine", "Cosine", "LINEAR"]),
    "prediction_type": names | st.sampled_from([*values(PredictionType), "eps", "v"]),
    "timestep_spacing": names | st.sampled_from([*values(TimestepSpacing), "Trailing"]),
    "ddpm_variance": names | st.sampled_from([*values(DdpmVariance), "fixed_small"]),
    "noise_scheduler_type": names | st.sampled_from(["DDPM", "DDIM", "ddim", "PNDM"]),
    "denoiser_type": names | st.sampled_from(["mlp", "unet", "transformer"]),
    "guidance_condition": names | st.sampled_from(["observation", "goal", "state"]),
    "vision_backbone": names | st.sampled_from(["resnet18", "vit"]),
    "eta": floats,
    "beta_start": floats,
    "beta_end": floats,
    "clip_sample": st.booleans(),
    "clip_sample_range": floats,
    "condition_dropout_prob": floats,
    "guidance_scale": floats,
    "ema_decay": floats,
    "down_dims": st.lists(st.integers(-8, 64), max_size=3).map(tuple),
    # n_groups <= 0 is left out here: see the test below
    "n_groups": st.integers(1, 16),
    "resize_shape": shapes,
    "crop_shape": shapes,
}


def _assert_refused_well(error: BaseException) -> None:
    assert isinstance(error, ValueError), f"{type(error).__name__} instead of ValueError: {error!r}"
    message = str(error)
    assert "\n" not in message, message
    named = re.findall(r"`(\w+)`", message)
    assert named and set(named) <= FIELDS, message
    # raised by our validator (or our enum parser), not from deep inside a library
    origin = traceback.extract_tb(error.__traceback__)[-1].filename
    assert PACKAGE in Path(origin).parts, (origin, message)


@settings(max_examples=300, **SETTINGS)
@given(
    overrides=st.sets(st.sampled_from(sorted(ARBITRARY)), min_size=1, max_size=3).flatmap(
        lambda names: st.fixed_dictionaries({k: ARBITRARY[k] for k in names})
    ),
    unet=st.booleans(),
)
def test_every_refused_config_is_refused_with_a_one_line_value_error_naming_the_field(overrides, unet):
    kw = {"device": "cpu", **({"denoiser_type": "unet", "down_dims": (8, 16)} if unet else {}), **overrides}
    try:
        DdpmHeadConfig(**kw)
    except Exception as e:  # noqa: BLE001 - the property is about which exceptions escape
        _assert_refused_well(e)


@pytest.mark.parametrize("n_groups", [0, -8])
def test_a_non_positive_n_groups_is_refused_with_a_value_error_naming_it(n_groups):
    with pytest.raises(Exception) as info:
        DdpmHeadConfig(device="cpu", denoiser_type="unet", n_groups=n_groups)
    _assert_refused_well(info.value)
    assert "`n_groups`" in str(info.value)

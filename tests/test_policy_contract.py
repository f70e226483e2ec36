"""The policy's contract with LeRobot and its callers: class annotations, gradients, dtypes, the chunk API."""

from __future__ import annotations

import inspect

import pytest
import torch
from helpers import make_batch, make_config
from lerobot.configs import PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import get_policy_class, make_policy_config

from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy


def test_the_config_annotation_of_the_policy_is_a_pretrained_config_class():
    # LeRobot's tests/policies/test_policies.py::test_get_policy_and_config_classes does exactly this; with
    # postponed annotations the annotation is the string 'DdpmHeadConfig' and issubclass raises TypeError.
    policy_cls = get_policy_class("ddpm_head")
    annotation = inspect.signature(policy_cls.__init__).parameters["config"].annotation
    assert isinstance(annotation, type) and issubclass(annotation, PreTrainedConfig)
    assert issubclass(make_policy_config("ddpm_head").__class__, annotation)


CASES = {
    "mlp": {},
    "unet": {"denoiser_type": "unet", "down_dims": (16, 32)},
    "mlp_dropout_goal": {"condition_dropout_prob": 0.5, "guidance_condition": "goal"},
    "images": {
        "input_features": {
            "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
            "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
        },
        "crop_shape": (28, 28),
    },
}


@pytest.mark.parametrize("case", list(CASES))
def test_after_one_backward_every_trainable_parameter_has_a_gradient(case):
    # LeRobot's stats script (tests/artifacts/policies/save_policy_to_safetensors.py) reads param.grad.mean()
    # of every parameter with requires_grad; DDP without find_unused_parameters also needs every one used.
    torch.manual_seed(0)
    cfg = make_config(**CASES[case])
    policy = DdpmHeadPolicy(cfg).train()
    loss, _ = policy.forward(make_batch(cfg, batch_size=4))
    loss.backward()
    no_grad = [name for name, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert no_grad == []
    assert policy.model.null_cond.requires_grad is (cfg.condition_dropout_prob > 0)


def test_null_cond_without_dropout_is_kept_but_never_trained_and_the_optimizer_state_still_loads(tmp_path):
    torch.manual_seed(0)
    cfg = make_config(optimizer_weight_decay=0.1)
    policy = DdpmHeadPolicy(cfg)
    torch.nn.init.normal_(policy.model.null_cond)
    before = policy.model.null_cond.detach().clone()
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    for seed in range(2):
        loss, _ = policy.forward(make_batch(cfg, batch_size=4, seed=seed))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert torch.equal(policy.model.null_cond, before)  # not even weight decay touched it
    # the optimiser sees the same parameter list as with dropout (an older checkpoint's optimizer state fits)
    with_dropout = DdpmHeadPolicy(make_config(optimizer_weight_decay=0.1, condition_dropout_prob=0.1))
    opt_dropout = cfg.get_optimizer_preset().build(with_dropout.get_optim_params())
    opt_dropout.load_state_dict(opt.state_dict())
    # the weights, null_cond included, save and load under the same keys; fine-tuning with dropout trains it
    policy.save_pretrained(tmp_path)
    tuned = DdpmHeadPolicy.from_pretrained(tmp_path, config=make_config(condition_dropout_prob=0.1))
    assert torch.equal(tuned.model.null_cond, before) and tuned.model.null_cond.requires_grad


@pytest.mark.parametrize("denoiser_type", ["mlp", "unet"])
def test_a_bfloat16_policy_trains_a_step_and_samples_finite_actions_from_float32_batches(denoiser_type):
    torch.manual_seed(0)
    cfg = make_config(denoiser_type=denoiser_type, down_dims=(16, 32), prediction_type="epsilon")
    policy = DdpmHeadPolicy(cfg).to(torch.bfloat16)
    batch = make_batch(cfg, batch_size=4)  # float32, as LeRobot's normaliser leaves it
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    loss, _ = policy.forward(batch)
    loss.backward()
    opt.step()
    policy.update()
    assert torch.isfinite(loss) and all(p.dtype == torch.bfloat16 for p in policy.parameters())
    policy.eval()
    chunk = policy.predict_action_chunk({k: v for k, v in batch.items() if k.startswith("observation")})
    assert chunk.shape == (4, cfg.n_action_steps, 2) and chunk.dtype == torch.bfloat16
    assert bool(torch.isfinite(chunk).all())
    action = policy.select_action(
        {"observation.state": torch.zeros(1, 4), "observation.environment_state": torch.zeros(1, 2)}
    )
    assert action.shape == (1, 2) and bool(torch.isfinite(action).all())


def _obs(cfg, batch_size=2, seed=0):
    return {k: v for k, v in make_batch(cfg, batch_size=batch_size, seed=seed).items() if k.startswith("observation")}


def test_predict_action_chunk_uses_the_history_in_the_batch_not_the_queues():
    torch.manual_seed(0)
    cfg = make_config(n_obs_steps=2)
    policy = DdpmHeadPolicy(cfg).eval()
    torch.nn.init.normal_(policy.ema_model.denoiser.out.weight)  # an untrained MLP outputs 0 for any input
    batch, other = _obs(cfg, seed=0), _obs(cfg, seed=1)
    noise = torch.randn(2, cfg.horizon, 2)
    fresh = policy.predict_action_chunk(batch, noise=noise)
    policy.select_action({k: v[:, -1] for k, v in other.items()}, noise=noise)  # fills the queues with `other`
    queued = {k: list(q) for k, q in policy._queues.items()}
    assert torch.equal(policy.predict_action_chunk(batch, noise=noise), fresh)  # the queues are not read ...
    assert {k: len(q) for k, q in policy._queues.items()} == {k: len(q) for k, q in queued.items()}  # ... nor changed
    older_changed = {k: torch.stack([v[:, 0] + 1, v[:, 1]], dim=1) for k, v in batch.items()}
    assert not torch.allclose(policy.predict_action_chunk(older_changed, noise=noise), fresh)  # each frame counts


def test_predict_action_chunk_without_the_time_axis_is_refused_with_the_shape_expected_unless_one_step():
    cfg = make_config(n_obs_steps=2)
    policy = DdpmHeadPolicy(cfg).eval()
    with pytest.raises(
        ValueError,
        match=r"^predict_action_chunk: 'observation.state' has shape \(3, 4\), but "
        r"n_obs_steps=2 needs \(B, 2, 4\): the last 2 observations, oldest first;",
    ):
        policy.predict_action_chunk({k: v[:, -1] for k, v in _obs(cfg, batch_size=3).items()})
    with pytest.raises(ValueError, match=r"has shape \(3, 3, 4\), but n_obs_steps=2 needs \(B, 2, 4\)"):
        policy.predict_action_chunk({k: torch.cat([v, v[:, :1]], dim=1) for k, v in _obs(cfg, batch_size=3).items()})

    one = DdpmHeadPolicy(make_config(n_obs_steps=1, horizon=8, n_action_steps=4)).eval()
    torch.nn.init.normal_(one.ema_model.denoiser.out.weight)
    batch, noise = _obs(one.config, batch_size=3), torch.randn(3, 8, 2)
    flat = {k: v[:, 0] for k, v in batch.items()}  # (B, dim): what an async inference server sends
    assert torch.equal(one.predict_action_chunk(flat, noise=noise), one.predict_action_chunk(batch, noise=noise))

"""The LeRobot contract of DdpmHeadPolicy: shapes, queues, EMA, guidance, save/load, no mutation."""

from __future__ import annotations

import copy

import pytest
import torch
from helpers import make_batch, make_config

from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy


def _train(policy, steps=5, seed=0):
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    policy.train()
    for k in range(steps):
        loss, _ = policy.forward(make_batch(policy.config, seed=seed + k))
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
    policy.eval()
    return policy


class CallCounter:
    """Counts denoising network calls (each runs the trunk once: `forward_conditioned`)."""

    def __init__(self, denoiser):
        self.calls, self.batch_sizes = 0, []
        inner = denoiser.forward_conditioned

        def counted(x_t, films):
            self.calls += 1
            self.batch_sizes.append(x_t.shape[0])
            return inner(x_t, films)

        denoiser.forward_conditioned = counted


@pytest.mark.parametrize("denoiser_type", ["mlp", "unet"])
@pytest.mark.parametrize("prediction_type", ["epsilon", "sample", "v_prediction"])
def test_forward_and_sampling_shapes(denoiser_type, prediction_type):
    cfg = make_config(denoiser_type=denoiser_type, prediction_type=prediction_type, down_dims=(16, 32))
    policy = DdpmHeadPolicy(cfg)
    loss, info = policy.forward(make_batch(cfg))
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert {f"{prediction_type}_mse", "pred_x0_mse", "cond_dropped_frac"} <= set(info)
    per_sample, _ = policy.forward(make_batch(cfg), reduction="none")
    assert per_sample.shape == (8,)
    policy.eval()
    chunk = policy.predict_action_chunk(make_batch(cfg, batch_size=3))
    assert chunk.shape == (3, cfg.n_action_steps, 2)
    assert float(chunk.abs().max()) <= cfg.clip_sample_range + 1e-6


def test_select_action_plans_once_per_n_action_steps_and_reset_clears_the_queue():
    cfg = make_config(n_action_steps=4, num_inference_steps=3)
    policy = DdpmHeadPolicy(cfg).eval()
    counter = CallCounter(policy.inference_model.denoiser)
    obs = {"observation.state": torch.randn(2, 4), "observation.environment_state": torch.randn(2, 2)}
    actions = [policy.select_action(obs) for _ in range(9)]
    assert all(a.shape == (2, 2) for a in actions)
    assert counter.calls == 3 * 3  # 3 chunks (steps 0, 4, 8) x 3 denoising steps
    policy.reset()
    policy.select_action(obs)
    assert counter.calls == 4 * 3


def test_the_batch_is_not_mutated():
    cfg = make_config(condition_dropout_prob=0.5)
    policy = DdpmHeadPolicy(cfg)
    batch = make_batch(cfg)
    before = copy.deepcopy(batch)
    policy.forward(batch)
    obs = {
        "observation.state": torch.randn(1, 4),
        "observation.environment_state": torch.randn(1, 2),
        "action": torch.zeros(1, 2),
    }
    obs_before = copy.deepcopy(obs)
    policy.eval().select_action(obs)
    for b, ref in ((batch, before), (obs, obs_before)):
        assert b.keys() == ref.keys()
        assert all(torch.equal(b[k], ref[k]) for k in b)


def test_ema_tracks_the_weights_and_is_used_for_sampling():
    policy = _train(DdpmHeadPolicy(make_config(ema_decay=0.9)), steps=20)
    online = torch.nn.utils.parameters_to_vector(policy.model.parameters())
    ema = torch.nn.utils.parameters_to_vector(policy.ema_model.parameters())
    assert int(policy.ema_step) == 20
    assert not torch.allclose(online, ema)  # a real average, not a copy
    assert not any(p.requires_grad for p in policy.ema_model.parameters())
    assert policy.inference_model is policy.ema_model
    # the EMA is not what the optimiser sees
    assert {id(p) for p in policy.get_optim_params()} == {id(p) for p in policy.model.parameters()}


def test_save_load_is_bit_exact_with_ema(tmp_path):
    policy = _train(DdpmHeadPolicy(make_config()), steps=5)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = DdpmHeadPolicy.from_pretrained(tmp_path / "ckpt")
    sd, sd2 = policy.state_dict(), loaded.state_dict()
    assert sd.keys() == sd2.keys() and any(k.startswith("ema_model.") for k in sd)
    assert all(torch.equal(sd[k], sd2[k]) for k in sd)
    noise = torch.randn(2, policy.config.horizon, 2)
    batch = make_batch(policy.config, batch_size=2)
    torch.testing.assert_close(
        policy.predict_action_chunk(batch, noise=noise), loaded.predict_action_chunk(batch, noise=noise), rtol=0, atol=0
    )


def test_sampler_settings_change_on_a_loaded_checkpoint(tmp_path):
    policy = _train(DdpmHeadPolicy(make_config(num_inference_steps=10)), steps=2)
    policy.save_pretrained(tmp_path / "ckpt")
    cfg = copy.deepcopy(policy.config)
    cfg.num_inference_steps, cfg.noise_scheduler_type = 4, "DDPM"
    loaded = DdpmHeadPolicy.from_pretrained(tmp_path / "ckpt", config=cfg)
    counter = CallCounter(loaded.inference_model.denoiser)
    loaded.predict_action_chunk(make_batch(cfg, batch_size=1))
    assert counter.calls == 4
    loaded.config.num_inference_steps = 2  # and on a live policy, without rebuilding anything
    loaded.predict_action_chunk(make_batch(cfg, batch_size=1))
    assert counter.calls == 6


def test_guidance_scale_one_costs_one_call_a_step_and_other_scales_one_batched_call():
    cfg = make_config(condition_dropout_prob=0.2, num_inference_steps=5)
    policy = DdpmHeadPolicy(cfg).eval()
    counter = CallCounter(policy.inference_model.denoiser)
    policy.predict_action_chunk(make_batch(cfg, batch_size=3))
    assert counter.calls == 5 and set(counter.batch_sizes) == {3}
    policy.config.guidance_scale = 3.0
    policy.predict_action_chunk(make_batch(cfg, batch_size=3))
    assert counter.calls == 10 and counter.batch_sizes[-1] == 6


@pytest.mark.parametrize("condition,expected_changed", [("observation", slice(0, 12)), ("goal", None)])
def test_condition_dropout_replaces_exactly_the_configured_part(condition, expected_changed):
    cfg = make_config(condition_dropout_prob=0.5, guidance_condition=condition)
    model = DdpmHeadPolicy(cfg).model
    torch.nn.init.normal_(model.null_cond)
    cond = model.encoder(make_batch(cfg, batch_size=2))  # per step [state(4) | env(2)], 2 steps: 12 dims
    dropped = model.drop_condition(cond, torch.tensor([True, False]))
    assert torch.equal(dropped[1], cond[1])
    changed = dropped[0] != cond[0]
    if condition == "observation":
        assert bool(changed.all())
    else:  # only the goal dims (4, 5, 10, 11) change: the robot's own state stays in view
        assert changed.nonzero().flatten().tolist() == [4, 5, 10, 11]


def test_image_inputs_with_a_resnet_encoder():
    from lerobot.configs.types import FeatureType, PolicyFeature

    cfg = make_config(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
            "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 72, 72)),
        },
        crop_shape=(64, 64),  # ResNet-18: a 2x2 feature map
        spatial_softmax_num_keypoints=8,
        vision_backbone="resnet18",
    )
    policy = DdpmHeadPolicy(cfg)
    batch = make_batch(cfg, batch_size=2)
    loss, _ = policy.forward(batch)
    loss.backward()
    assert policy.model.encoder.rgb_encoders[0].trunk[0].weight.grad is not None
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in policy.modules())  # group norm
    policy.eval()
    assert policy.select_action(
        {"observation.state": torch.randn(2, 4), "observation.image": torch.rand(2, 3, 72, 72)}
    ).shape == (2, 2)


def test_nan_observations_raise_instead_of_acting():
    policy = DdpmHeadPolicy(make_config()).eval()
    obs = {
        "observation.state": torch.tensor([[0.0, float("nan"), 0.0, 0.0]]),
        "observation.environment_state": torch.zeros(1, 2),
    }
    with pytest.raises(ValueError, match="observation.state.*NaN or inf"):
        policy.select_action(obs)


def test_same_seed_gives_identical_weights_and_actions():
    def run():
        torch.manual_seed(0)
        p = _train(DdpmHeadPolicy(make_config(condition_dropout_prob=0.1)), steps=5)
        torch.manual_seed(1)
        return torch.nn.utils.parameters_to_vector(p.parameters()), p.predict_action_chunk(
            make_batch(p.config, batch_size=2)
        )

    (w1, a1), (w2, a2) = run(), run()
    assert torch.equal(w1, w2) and torch.equal(a1, a2)


@pytest.mark.parametrize("denoiser_type", ["mlp", "unet"])
def test_precomputed_conditioning_is_exactly_the_plain_forward(denoiser_type):
    from lerobot_ddpm_head.denoiser import prepare

    cfg = make_config(denoiser_type=denoiser_type, down_dims=(16, 32))
    net = DdpmHeadPolicy(cfg).model.denoiser
    torch.nn.init.normal_(net.out.weight) if denoiser_type == "mlp" else None
    cond, x = torch.randn(3, 12), torch.randn(3, cfg.horizon, 2)
    timesteps = torch.tensor([9, 19, 59, 99])
    denoise = prepare(net, cond, timesteps)
    for t in timesteps.tolist():
        tt = torch.full((3,), t)
        # (n·B-row and B-row matrix products may round differently in the last bits)
        torch.testing.assert_close(denoise(x, tt), net(x, tt, cond), atol=1e-5, rtol=1e-4)


def test_several_noise_draws_per_loaded_sample():
    """noise_samples_per_item=K trains on K (t, ε) draws of every sample: K·B rows through the network, one
    loss per loaded sample."""
    cfg = make_config(noise_samples_per_item=3)
    policy = DdpmHeadPolicy(cfg)
    rows = []
    inner = policy.model.denoiser.forward
    policy.model.denoiser.forward = lambda x, t, c: rows.append(x.shape[0]) or inner(x, t, c)
    per_sample, _ = policy.forward(make_batch(cfg, batch_size=5), reduction="none")
    assert rows == [15] and per_sample.shape == (5,)

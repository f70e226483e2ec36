"""The seed's claim: where the demonstrations go left *or* right, the diffusion head commits to one way,
while a regressor trained with MSE predicts their mean (and drives into the obstacle)."""

from __future__ import annotations

import pytest
import torch
from helpers import HORIZON, MODE, make_config, two_mode_batch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    cfg = make_config(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (2,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
        n_obs_steps=1,
        horizon=HORIZON,
        n_action_steps=1,
        ema_decay=0.99,
    )
    policy = DdpmHeadPolicy(cfg)
    g = torch.Generator().manual_seed(0)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=2e-3)
    regressor = torch.nn.Sequential(torch.nn.Linear(2, 64), torch.nn.ReLU(), torch.nn.Linear(64, HORIZON))
    opt_r = torch.optim.Adam(regressor.parameters(), lr=1e-2)
    for _ in range(1200):
        batch = two_mode_batch(128, g)
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
        loss_r = torch.nn.functional.mse_loss(regressor(batch["observation.state"][:, 0]), batch["action"][..., 0])
        opt_r.zero_grad()
        loss_r.backward()
        opt_r.step()
    return policy.eval(), regressor


def _chunk_means(policy, n=400):
    obs = {"observation.state": torch.zeros(n, 1, 2)}
    with torch.no_grad():
        cond = policy.inference_model.encoder(obs)
        chunks = policy.inference_model.sample(cond, generator=torch.Generator().manual_seed(1))  # (n, H, 1)
    return chunks.mean(dim=(1, 2))


@pytest.mark.parametrize("sampler,steps", [("DDIM", 10), ("DDPM", 100)])
def test_diffusion_head_samples_both_modes_and_not_their_mean(trained, sampler, steps):
    policy, _ = trained
    policy.config.noise_scheduler_type, policy.config.num_inference_steps = sampler, steps
    m = _chunk_means(policy)
    left, right = float((m < -0.4).float().mean()), float((m > 0.4).float().mean())
    between = float((m.abs() < 0.4).float().mean())
    assert 0.3 < left < 0.7 and 0.3 < right < 0.7, (left, right)
    assert between < 0.05, between
    # and each committed chunk is near its mode, not smeared toward 0
    assert abs(float(m[m > 0.4].mean()) - MODE) < 0.1


def test_mse_regressor_predicts_the_mean(trained):
    _, regressor = trained
    with torch.no_grad():
        pred = regressor(torch.zeros(1, 2))
    assert float(pred.abs().max()) < 0.15  # the average of the two routes: straight into the obstacle

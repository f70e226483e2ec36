"""Config validation: every bad value gives an error that names the field, the value and what would do."""

from __future__ import annotations

import json

import pytest
from helpers import make_config
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_ddpm_head import DdpmHeadConfig
from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

BAD_FIELDS = [
    ({"kernel_size": 4, "denoiser_type": "unet"}, r"`kernel_size`=4 must be odd.*\(e\.g\. 3 or 5\)"),
    ({"clip_sample_range": float("nan")}, r"`clip_sample_range`=nan must be a finite number"),
    ({"guidance_scale": float("inf"), "condition_dropout_prob": 0.1}, r"`guidance_scale`=inf must be a finite number"),
    ({"guidance_scale": float("nan")}, r"`guidance_scale`=nan must be a finite number"),
    ({"mlp_hidden_dim": 0}, r"`mlp_hidden_dim`=0 must be a positive integer"),
    (
        {"beta_schedule": "cosin"},
        r"`?beta_schedule`?='cosin' is not a known noise schedule; use one of .*'squaredcos_cap_v2'",
    ),
    (
        {"prediction_type": "noise"},
        r"`?prediction_type`?='noise' is not a known prediction target; use one of 'epsilon'",
    ),
    (
        {"noise_scheduler_type": "ddim"},
        r"`noise_scheduler_type`='ddim' is not supported; use one of \['DDPM', 'DDIM'\]",
    ),
    ({"timestep_spacing": "even"}, r"`?timestep_spacing`?='even' is not a known spacing"),
    ({"num_inference_steps": 200}, r"`num_inference_steps`=200 must be between 1 and `num_train_timesteps`=100"),
    (
        {"denoiser_type": "unet", "horizon": 10, "down_dims": (64, 128, 256), "n_action_steps": 4},
        r"`horizon`=10 cannot be downsampled by the U-Net.*multiple of 4 \(e.g. 8 or 12\)",
    ),
    ({"n_action_steps": 16}, r"`n_action_steps`=16 is longer than what a chunk covers.*= 15"),
    ({"guidance_scale": 2.0}, r"`guidance_scale`=2.0 needs an unconditional model.*condition_dropout_prob=0.1"),
    ({"eta": 1.5}, r"`eta`=1.5 must lie in \[0, 1\]"),
    ({"guidance_condition": "state"}, r"`guidance_condition`='state' is not supported"),
    ({"denoiser_type": "transformer"}, r"`denoiser_type`='transformer' is not supported; use one of \['mlp', 'unet'\]"),
    ({"ddpm_variance": "large"}, r"`?ddpm_variance`?='large' is not a known DDPM variance"),
    ({"ema_decay": 1.0}, r"`ema_decay`=1.0 must lie in \[0, 1\)"),
    ({"horizon": 0}, r"`horizon`=0 must be a positive integer"),
    (
        {"pretrained_backbone_weights": "resnet18.pth", "vision_backbone": "resnet18"},
        (
            r"`pretrained_backbone_weights`='resnet18.pth' with `use_group_norm`=True would replace the loaded BatchNorm.*"
            r"--policy.use_group_norm=false"
        ),
    ),
    ({"drop_n_last_frames": -1}, r"`drop_n_last_frames`=-1 must be an integer >= 0, or null"),
    ({"n_groups": 0}, r"`n_groups`=0 must be a positive integer"),
    ({"vision_backbone": "vit"}, r"`vision_backbone`='vit' must be 'fast_cnn' or a torchvision ResNet"),
    (
        {"pretrained_backbone_weights": "r.pth", "use_group_norm": False},
        r"`pretrained_backbone_weights`='r.pth' needs a torchvision ResNet.*--policy.vision_backbone=resnet18",
    ),
    ({"fast_cnn_channels": (32, 0)}, r"`fast_cnn_channels`=\[32, 0\] must be one or more positive integers"),
    ({"random_shift_pad": -2}, r"`random_shift_pad`=-2 must be an integer >= 0"),
]


@pytest.mark.parametrize("overrides,message", BAD_FIELDS)
def test_bad_field_values_are_refused_with_the_fix(overrides, message):
    with pytest.raises(ValueError, match=message):
        DdpmHeadConfig(device="cpu", **overrides)


def test_defaults_are_valid_and_follow_lerobot_diffusion_names():
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    ours, theirs = DdpmHeadConfig(device="cpu"), DiffusionConfig(device="cpu")
    shared = ["horizon", "n_obs_steps", "n_action_steps", "num_train_timesteps", "num_inference_steps",
              "noise_scheduler_type", "beta_schedule", "beta_start", "beta_end", "prediction_type", "clip_sample",
              "clip_sample_range", "down_dims", "kernel_size", "n_groups", "diffusion_step_embed_dim",
              "use_film_scale_modulation", "vision_backbone", "crop_shape", "crop_is_random", "use_group_norm",
              "spatial_softmax_num_keypoints", "use_separate_rgb_encoder_per_camera", "do_mask_loss_for_padding",
              "drop_n_last_frames", "optimizer_lr", "optimizer_betas", "optimizer_eps", "optimizer_weight_decay",
              "pretrained_backbone_weights", "resize_shape"]  # fmt: skip
    for name in shared:
        assert hasattr(ours, name) and hasattr(theirs, name), name
    assert ours.observation_delta_indices == [-1, 0]
    assert ours.action_delta_indices == list(range(-1, 15))


def test_feature_checks():
    with pytest.raises(ValueError, match="needs an 'action' output feature"):
        DdpmHeadPolicy(make_config(output_features={}))
    with pytest.raises(ValueError, match="needs at least one observation feature"):
        DdpmHeadPolicy(make_config(input_features={}))
    img = lambda h, w: PolicyFeature(FeatureType.VISUAL, (3, h, w))  # noqa: E731
    with pytest.raises(ValueError, match=r"images of unequal size.*resize_shape"):
        DdpmHeadPolicy(
            make_config(input_features={"observation.images.a": img(32, 32), "observation.images.b": img(48, 48)})
        )
    with pytest.raises(ValueError, match="guidance_condition`='goal' drops 'observation.environment_state'"):
        DdpmHeadPolicy(make_config(input_features={"observation.state": PolicyFeature(FeatureType.STATE, (4,))},
                                   condition_dropout_prob=0.1, guidance_condition="goal"))  # fmt: skip
    with pytest.raises(ValueError, match=r"`crop_shape`=\[64, 64\] does not fit in images of size \(32, 32\)"):
        DdpmHeadPolicy(make_config(input_features={"observation.image": img(32, 32)}, crop_shape=(64, 64)))
    with pytest.raises(FileNotFoundError, match="never downloads weights"):
        DdpmHeadPolicy(
            make_config(
                input_features={"observation.image": img(32, 32)},
                pretrained_backbone_weights="/nope.pth",
                use_group_norm=False,
                vision_backbone="resnet18",
            )
        )


@pytest.mark.parametrize(
    "overrides,expected",
    [
        ({}, 7),  # 16 - 8 - 2 + 1, LeRobot diffusion's hard-coded default
        ({"horizon": 32, "n_action_steps": 8, "n_obs_steps": 2}, 23),
        ({"horizon": 8, "n_action_steps": 7, "n_obs_steps": 2}, 0),
        ({"drop_n_last_frames": 3}, 3),  # an explicit value is kept
        ({"drop_n_last_frames": 0}, 0),
    ],
)
def test_drop_n_last_frames_is_derived_from_the_chunk_layout_unless_given(overrides, expected):
    assert DdpmHeadConfig(device="cpu", **overrides).drop_n_last_frames == expected


def test_drop_n_last_frames_round_trips_and_is_what_lerobots_sampler_drops(tmp_path):
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets.sampler import EpisodeAwareSampler

    cfg = DdpmHeadConfig(device="cpu", horizon=24, n_action_steps=6)  # 24 - 6 - 2 + 1 = 17
    cfg._save_pretrained(tmp_path)
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert loaded.drop_n_last_frames == cfg.drop_n_last_frames == 17
    # a config.json of an older version (drop_n_last_frames: 7 written out, whatever the layout) loads as 7
    saved = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**saved, "drop_n_last_frames": 7}))
    assert PreTrainedConfig.from_pretrained(tmp_path).drop_n_last_frames == 7
    # lerobot_train.py builds its sampler with getattr(cfg, "drop_n_last_frames", 0)
    sampler = EpisodeAwareSampler([0, 40], [40, 70], drop_n_last_frames=getattr(loaded, "drop_n_last_frames", 0))
    assert sorted(sampler.indices) == [*range(40 - 17), *range(40, 70 - 17)]


def test_pretrained_backbone_weights_reach_the_trunk_with_batchnorm_kept(tmp_path):
    import torch
    import torchvision

    from lerobot_ddpm_head.vision import RgbEncoder

    net = torchvision.models.resnet18(weights=None)
    torch.nn.init.normal_(net.bn1.weight)  # not the default init, so that "kept" is visible
    torch.nn.init.normal_(net.bn1.running_mean)
    torch.save(net.state_dict(), tmp_path / "resnet18.pth")
    enc = RgbEncoder((3, 64, 64), pretrained_backbone_weights=str(tmp_path / "resnet18.pth"), use_group_norm=False)
    bn = enc.trunk[1]
    assert isinstance(bn, torch.nn.BatchNorm2d) and torch.equal(bn.weight, net.bn1.weight)
    assert torch.equal(bn.running_mean, net.bn1.running_mean)  # the shape probe at construction did not update it
    assert enc.trunk.training
    with pytest.raises(ValueError, match="pass use_group_norm=False"):
        RgbEncoder((3, 32, 32), pretrained_backbone_weights=str(tmp_path / "resnet18.pth"))

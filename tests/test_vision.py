"""Image encoders: shapes, gradients, augmentation only in training, several cameras, image-input refusals."""

from __future__ import annotations

import pytest
import torch
from helpers import make_batch, make_config
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy
from lerobot_ddpm_head.vision import RgbEncoder, random_shift


def image_config(cameras=("observation.images.front",), size=(32, 32), **overrides):
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (4,))}
    inputs.update({key: PolicyFeature(FeatureType.VISUAL, (3, *size)) for key in cameras})
    return make_config(input_features=inputs, spatial_softmax_num_keypoints=8, **overrides)


@pytest.mark.parametrize("backbone,size,fmap", [("fast_cnn", 64, 8), ("fast_cnn", 96, 12), ("resnet18", 64, 2)])
def test_encoder_gives_2k_features_and_gradients_reach_its_first_layer(backbone, size, fmap):
    enc = RgbEncoder((3, size, size), backbone=backbone, num_keypoints=16)
    assert enc.pool.pos.shape == (fmap * fmap, 2)  # the trunk's feature map: strides 2, 2, 2, 1 for fast_cnn
    out = enc(torch.randn(5, 3, size, size))
    assert out.shape == (5, 32) and enc.feature_dim == 32
    out.square().sum().backward()
    first = enc.trunk[0]
    assert isinstance(first, torch.nn.Conv2d) and first.weight.grad is not None and first.weight.grad.abs().sum() > 0
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in enc.modules())  # GroupNorm by default


def test_no_output_unit_can_switch_the_trunks_gradient_off():
    """The output layer is linear: however its units are pushed (here: biases far below zero, where a ReLU
    would give 0 for every image), the loss still reaches the trunk, and different images give different
    features."""
    enc = RgbEncoder((3, 64, 64), backbone="fast_cnn", num_keypoints=16)
    with torch.no_grad():
        enc.out[0].bias.fill_(-100.0)
    out = enc(torch.rand(4, 3, 64, 64))
    assert out.std(0).max() > 0
    out.square().sum().backward()
    assert enc.trunk[0].weight.grad.abs().sum() > 0


def test_a_trunk_whose_feature_map_is_one_pixel_is_refused():
    with pytest.raises(ValueError, match=r"images of 32x32 give the resnet18 trunk a 1x1 feature map.*fast_cnn"):
        RgbEncoder((3, 32, 32), backbone="resnet18")


def test_fast_cnn_is_small():
    enc = RgbEncoder((3, 96, 96), backbone="fast_cnn")
    assert sum(p.numel() for p in enc.parameters()) < 100_000


def test_random_shift_is_an_integer_translation_per_sample():
    x = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).view(2, 3, 8, 8).repeat(16, 1, 1, 1)  # 32 images
    y = random_shift(x, pad=2, generator=torch.Generator().manual_seed(0))
    assert y.shape == x.shape
    # each output is a crop of its replicate-padded input at some offset in [0, 4]²
    padded = torch.nn.functional.pad(x, (2, 2, 2, 2), mode="replicate")
    offsets = []
    for n in range(len(x)):
        hits = [(i, j) for i in range(5) for j in range(5) if torch.equal(padded[n, :, i : i + 8, j : j + 8], y[n])]
        assert hits, n
        offsets.append(hits[0])
    assert len(set(offsets)) > 3  # drawn per sample, not one shift for the batch


@pytest.mark.parametrize("crop", [None, (28, 28)])
def test_augmentation_only_in_training_same_image_same_features_in_eval(crop):
    torch.manual_seed(0)
    enc = RgbEncoder((3, 32, 32), backbone="fast_cnn", random_shift_pad=4, crop_shape=crop, num_keypoints=8)
    img = torch.rand(1, 3, 32, 32).repeat(8, 1, 1, 1)  # 8 copies of one image
    enc.eval()
    with torch.no_grad():
        a, b = enc(img), enc(img)
    assert torch.equal(a, b) and torch.allclose(a, a[:1].expand_as(a))
    enc.train()
    with torch.no_grad():
        c = enc(img)
    assert not torch.allclose(c, c[:1].expand_as(c))  # the copies were shifted differently
    # the policy's eval mode reaches the encoders: two chunks from the same observation and noise are equal
    cfg = image_config(random_shift_pad=4, crop_shape=crop)
    policy = DdpmHeadPolicy(cfg).eval()
    obs = {k: v[:1] for k, v in make_batch(cfg, 1).items() if k.startswith("observation")}
    noise = torch.randn(1, cfg.horizon, 2)
    assert torch.equal(policy.predict_action_chunk(obs, noise=noise), policy.predict_action_chunk(obs, noise=noise))


def test_no_shift_when_pad_is_zero_so_training_equals_eval():
    enc = RgbEncoder((3, 32, 32), backbone="fast_cnn", random_shift_pad=0, num_keypoints=8)
    img = torch.rand(4, 3, 32, 32)
    with torch.no_grad():
        assert torch.equal(enc.train()(img), enc.eval()(img))


@pytest.mark.parametrize("separate", [False, True])
@pytest.mark.parametrize("backbone,size", [("fast_cnn", 32), ("resnet18", 64)])
def test_two_cameras_with_shared_or_separate_weights_train_and_act(separate, backbone, size):
    cams = ("observation.images.front", "observation.images.wrist")
    cfg = image_config(cams, (size, size), use_separate_rgb_encoder_per_camera=separate, vision_backbone=backbone)
    policy = DdpmHeadPolicy(cfg)
    encoders = policy.model.encoder.rgb_encoders
    assert len(encoders) == (2 if separate else 1)
    assert policy.model.encoder.cond_dim == cfg.n_obs_steps * (4 + 2 * 16)  # state + 2 cameras x 2K
    batch = make_batch(cfg, batch_size=3)
    opt = torch.optim.SGD(policy.parameters(), lr=0.1)
    for _ in range(2):  # the denoiser's output layer starts at zero: from the second step on, gradients reach c
        opt.zero_grad()
        policy.forward(batch)[0].backward()
        opt.step()
    for enc in encoders:
        assert enc.trunk[0].weight.grad.abs().sum() > 0
    policy.eval()
    obs = {"observation.state": torch.randn(2, 4), **{k: torch.rand(2, 3, size, size) for k in cams}}
    assert policy.select_action(obs).shape == (2, 2)


def test_shared_encoder_batches_the_cameras_as_encoding_them_one_by_one_would():
    cams = ("observation.images.a", "observation.images.b", "observation.images.c")
    policy = DdpmHeadPolicy(image_config(cams)).eval()
    enc = policy.model.encoder
    batch = make_batch(policy.config, batch_size=2)
    with torch.no_grad():
        together = enc.encode_images(batch)  # (B, S, 3 · 2K)
        one_by_one = torch.cat([enc.rgb_encoders[0](batch[k].flatten(0, 1)).view(2, 2, -1) for k in cams], -1)
    assert together.shape == (2, 2, 48) and torch.allclose(together, one_by_one, atol=1e-6)


def test_state_only_policies_do_not_depend_on_the_vision_fields():
    names = lambda p: {k: tuple(v.shape) for k, v in p.state_dict().items()}  # noqa: E731
    base = DdpmHeadPolicy(make_config())
    for kw in ({"vision_backbone": "resnet18"}, {"random_shift_pad": 4}, {"fast_cnn_channels": (8,)}):
        assert names(DdpmHeadPolicy(make_config(**kw))) == names(base)
    assert not any("rgb" in k for k in names(base))


def test_save_and_load_of_a_two_camera_policy_is_exact(tmp_path):
    cams = ("observation.images.front", "observation.images.wrist")
    policy = DdpmHeadPolicy(image_config(cams, use_separate_rgb_encoder_per_camera=True, random_shift_pad=3)).eval()
    policy.save_pretrained(tmp_path)
    loaded = DdpmHeadPolicy.from_pretrained(tmp_path).eval()
    assert loaded.config.vision_backbone == "fast_cnn" and loaded.config.random_shift_pad == 3
    obs = {"observation.state": torch.randn(1, 2, 4), **{k: torch.rand(1, 2, 3, 32, 32) for k in cams}}
    noise = torch.randn(1, policy.config.horizon, 2)
    assert torch.equal(policy.predict_action_chunk(obs, noise=noise), loaded.predict_action_chunk(obs, noise=noise))


# ---------------------------------------------------------------- refusals (docs/reliability.md)
def test_a_camera_the_policy_expects_but_the_observation_lacks_is_named_with_the_rename_map():
    policy = DdpmHeadPolicy(image_config(("observation.images.front",))).eval()
    obs = {"observation.state": torch.randn(1, 4), "observation.images.top": torch.rand(1, 3, 32, 32)}
    with pytest.raises(ValueError) as info:
        policy.select_action(obs)
    msg = str(info.value)
    assert "\n" not in msg and "camera 'observation.images.front'" in msg
    assert """--rename_map='{"observation.images.top": "observation.images.front"}'""" in msg
    with pytest.raises(ValueError, match=r"predict_action_chunk: .*camera 'observation.images.front'"):
        policy.predict_action_chunk({k: v.unsqueeze(1).repeat(1, 2, *[1] * (v.ndim - 1)) for k, v in obs.items()})


def test_frames_of_another_size_are_refused_unless_the_policy_resizes():
    policy = DdpmHeadPolicy(image_config(("observation.images.front",), size=(32, 32))).eval()
    obs = {"observation.state": torch.randn(1, 4), "observation.images.front": torch.rand(1, 3, 48, 40)}
    with pytest.raises(ValueError) as info:
        policy.select_action(obs)
    msg = str(info.value)
    assert "\n" not in msg and "camera 'observation.images.front' gives frames of shape (3, 48, 40)" in msg
    assert "--env.observation_height=32 --env.observation_width=32" in msg and "--policy.resize_shape='[32,32]'" in msg
    batch = make_batch(policy.config, batch_size=2)
    batch["observation.images.front"] = torch.rand(2, 2, 3, 40, 40)
    with pytest.raises(ValueError, match=r"camera 'observation.images.front' gives frames of shape \(3, 40, 40\)"):
        policy.train().forward(batch)
    resizing = DdpmHeadPolicy(image_config(("observation.images.front",), size=(32, 32), resize_shape=(24, 24)))
    assert resizing.eval().select_action(obs).shape == (1, 2)  # any size: resized to 24x24 inside the encoder


def _image_dataset_meta(tmp_path, cameras: dict[str, tuple[int, int]]):
    from lerobot.datasets import LeRobotDataset

    img = lambda h, w: {"dtype": "image", "shape": (h, w, 3), "names": ["height", "width", "channels"]}  # noqa: E731
    features = {k: img(*hw) for k, hw in cameras.items()}
    features["observation.state"] = {"dtype": "float32", "shape": (4,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (2,), "names": None}
    return LeRobotDataset.create(repo_id="local/img", fps=10, features=features, root=tmp_path / "ds").meta


def test_fine_tuning_on_a_dataset_without_the_camera_names_it_and_the_rename_map(tmp_path):
    from lerobot_ddpm_head import validation

    meta = _image_dataset_meta(tmp_path, {"observation.images.top": (32, 32)})
    cfg = image_config(("observation.images.front",))
    with pytest.raises(ValueError) as info:
        validation.check_dataset_features(cfg, meta)
    msg = str(info.value)
    assert (
        "\n" not in msg and "camera 'observation.images.front'" in msg and "cameras: ['observation.images.top']" in msg
    )
    assert """--rename_map='{"observation.images.top": "observation.images.front"}'""" in msg


def test_fine_tuning_on_images_of_another_size_is_refused_unless_the_policy_resizes(tmp_path):
    from lerobot_ddpm_head import validation

    meta = _image_dataset_meta(tmp_path, {"observation.images.front": (48, 48)})
    with pytest.raises(ValueError, match=r"'observation.images.front' is \(3, 48, 48\) in the dataset .*resize_shape"):
        validation.check_dataset_features(image_config(("observation.images.front",)), meta)
    validation.check_dataset_features(image_config(("observation.images.front",), resize_shape=(32, 32)), meta)


def test_training_augmentation_draws_from_the_policys_saved_generator_not_the_global_rng():
    policy = DdpmHeadPolicy(image_config(crop_shape=(28, 28), random_shift_pad=4)).train()
    batch = make_batch(policy.config, batch_size=4)
    global_before = torch.get_rng_state()
    policy.forward(batch)
    assert torch.equal(torch.get_rng_state(), global_before)  # so that LeRobot's --resume continues the stream
    encoder = policy.model.encoder
    gen = torch.Generator().manual_seed(3)
    first = encoder(batch, gen)
    assert torch.equal(encoder(batch, torch.Generator().manual_seed(3)), first)  # same generator state, same crops
    assert not torch.equal(encoder(batch, gen), first)  # the next draw differs

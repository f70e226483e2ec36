"""Bad inputs from outside the config: datasets that do not fit, bad stats, foreign or incomplete checkpoints.

Each is refused with one line naming the problem and the fix (docs/reliability.md lists them all), the way
`lerobot-train` / `lerobot-eval` reach our code: through LeRobot's `make_policy`.
"""

from __future__ import annotations

import logging
import shutil
from types import SimpleNamespace

import pytest
import torch
from helpers import make_config, write_toy_dataset
from lerobot.configs import PreTrainedConfig
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy
from lerobot_ddpm_head.processor_ddpm_head import make_ddpm_head_pre_post_processors


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A ddpm_head checkpoint folder as lerobot-train leaves it: config, weights, processors (state 4, env 2, action 2)."""
    path = tmp_path_factory.mktemp("ckpt")
    cfg = make_config()
    policy = DdpmHeadPolicy(cfg)
    policy.save_pretrained(path)
    stats = {
        k: {"min": torch.full(ft.shape, -1.0), "max": torch.full(ft.shape, 1.0)}
        for k, ft in {**cfg.input_features, **cfg.output_features}.items()
    }
    pre, post = make_ddpm_head_pre_post_processors(cfg, stats)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path


def finetune(checkpoint, meta):
    """What `lerobot-train --policy.path=<checkpoint> --dataset...` does before its first step."""
    cfg = PreTrainedConfig.from_pretrained(checkpoint)
    cfg.pretrained_path = checkpoint
    return make_policy(cfg, ds_meta=meta)


def toy_meta(tmp_path, **kw):
    write_toy_dataset(tmp_path / "ds", n_episodes=1, length=12, **kw)
    return LeRobotDatasetMetadata("local/toy", root=tmp_path / "ds")


def test_finetune_on_the_same_shapes_loads(checkpoint, tmp_path):
    policy = finetune(checkpoint, toy_meta(tmp_path))
    assert torch.equal(policy.model.null_cond, DdpmHeadPolicy.from_pretrained(checkpoint).model.null_cond)


def test_wrong_action_dimension_names_the_feature(checkpoint, tmp_path):
    # LeRobot alone: "Error(s) in loading state_dict ... size mismatch for model.denoiser..." from torch.
    with pytest.raises(ValueError, match=r"trained with 'action' of shape \(2,\) but this dataset/config has \(1,\)"):
        finetune(checkpoint, toy_meta(tmp_path, action_dim=1))


def test_wrong_state_dimension_names_the_feature(checkpoint, tmp_path):
    with pytest.raises(
        ValueError, match=r"'observation.state' is \(3,\) in the dataset but the policy was built for \(4,\)"
    ):
        finetune(checkpoint, toy_meta(tmp_path, state_dim=3))


def test_dataset_without_a_feature_the_checkpoint_needs(checkpoint, tmp_path):
    with pytest.raises(ValueError, match=r"expects the feature 'observation.environment_state'.*lacks.*--rename_map"):
        finetune(checkpoint, toy_meta(tmp_path, env_dim=0))


def test_images_of_another_size(tmp_path):
    img = lambda h, w: {"dtype": "image", "shape": (h, w, 3), "names": ["height", "width", "channels"]}  # noqa: E731
    meta = SimpleNamespace(
        repo_id="x",
        features={"observation.image": img(48, 48), "action": {"dtype": "float32", "shape": (2,), "names": None}},
    )
    from lerobot.configs.types import FeatureType, PolicyFeature

    cfg = make_config(input_features={"observation.image": PolicyFeature(FeatureType.VISUAL, (3, 32, 32))})
    with pytest.raises(
        ValueError,
        match=r"'observation.image' is \(3, 48, 48\) in the dataset but .* \(3, 32, 32\); set --policy.resize_shape",
    ):
        DdpmHeadPolicy(cfg, dataset_meta=meta)


def good_stats(cfg):
    return {
        k: {"min": torch.full(ft.shape, -1.0), "max": torch.full(ft.shape, 1.0)}
        for k, ft in {**cfg.input_features, **cfg.output_features}.items()
    }


def test_missing_stats_are_refused_where_lerobot_would_skip_normalisation():
    cfg = make_config()
    stats = good_stats(cfg)
    del stats["observation.environment_state"]
    with pytest.raises(ValueError, match=r"stats lack \['min', 'max'\] for 'observation.environment_state'.*silently"):
        DdpmHeadPolicy(cfg, dataset_stats=stats)
    # ... and what LeRobot's own normaliser does with them: passes the raw values through.
    pre, _ = make_ddpm_head_pre_post_processors(cfg, stats)
    out = pre({"observation.state": torch.zeros(4), "observation.environment_state": torch.tensor([5.0, -7.0])})
    assert out["observation.environment_state"].flatten().tolist() == [5.0, -7.0]


def test_non_finite_or_inverted_stats_are_refused():
    cfg = make_config()
    stats = good_stats(cfg)
    stats["observation.state"]["max"] = torch.tensor([1.0, float("nan"), 1.0, 1.0])
    with pytest.raises(ValueError, match=r"'max' of 'observation.state' contain NaN or inf"):
        DdpmHeadPolicy(cfg, dataset_stats=stats)
    stats["observation.state"]["max"] = torch.full((4,), -2.0)
    with pytest.raises(ValueError, match=r"'observation.state' have min > max"):
        DdpmHeadPolicy(cfg, dataset_stats=stats)


def test_degenerate_stats_warn_and_lerobot_blows_small_deviations_up(caplog):
    cfg = make_config()
    stats = good_stats(cfg)
    stats["observation.state"]["min"][2] = stats["observation.state"]["max"][2] = 0.5
    stats["action"]["min"][1] = stats["action"]["max"][1] = 0.0  # constant action dims are harmless: no warning
    with caplog.at_level(logging.WARNING, logger="lerobot_ddpm_head.validation"):
        DdpmHeadPolicy(cfg, dataset_stats=stats)
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1 and "'observation.state' is constant in the dataset at dims [2]" in warnings[0]
    pre, post = make_ddpm_head_pre_post_processors(cfg, stats)
    x = pre(
        {
            "observation.state": torch.tensor([0.0, 0.0, 0.5 + 1e-3, 0.0]),
            "observation.environment_state": torch.zeros(2),
        }
    )
    assert x["observation.state"][0, 2] > 1e4  # LeRobot's eps=1e-8: a 1e-3 deviation becomes ~2e5
    assert post(torch.tensor([[0.3, -1.0]]))[0, 1] == 0.0  # the constant action comes back exactly


def test_checkpoint_of_another_policy_type(tmp_path):
    from lerobot.policies.act.configuration_act import ACTConfig

    ACTConfig(device="cpu")._save_pretrained(tmp_path)
    with pytest.raises(TypeError, match=r"config of policy type 'act' .* not a ddpm_head checkpoint"):
        DdpmHeadPolicy.from_pretrained(tmp_path)


def test_weights_that_do_not_match_config(checkpoint, tmp_path):
    shutil.copytree(checkpoint, tmp_path / "c")
    cfg = make_config(mlp_hidden_dim=32)  # another network size than the weights
    cfg._save_pretrained(tmp_path / "c")
    with pytest.raises(
        ValueError, match=r"does not fit this config: '.*fc1.bias' is \(64,\) in the checkpoint but \(32,\) here"
    ):
        DdpmHeadPolicy.from_pretrained(tmp_path / "c")


def test_checkpoint_without_ema_gets_its_ema_from_the_weights(tmp_path):
    p = DdpmHeadPolicy(make_config(use_ema=False))
    torch.nn.init.normal_(p.model.null_cond)
    p.save_pretrained(tmp_path)
    q = DdpmHeadPolicy.from_pretrained(tmp_path, config=make_config(use_ema=True))
    assert torch.equal(q.ema_model.null_cond, p.model.null_cond)  # not the random init


def test_checkpoint_without_processors(checkpoint, tmp_path, caplog):
    shutil.copytree(checkpoint, tmp_path / "c")
    for f in (tmp_path / "c").glob("policy_*processor*"):
        f.unlink()
    with caplog.at_level(logging.WARNING, logger="lerobot_ddpm_head.validation"):
        policy = DdpmHeadPolicy.from_pretrained(tmp_path / "c")
    assert any(
        "lacks ['policy_preprocessor.json', 'policy_postprocessor.json']" in r.getMessage() for r in caplog.records
    )
    from lerobot.processor.pipeline import ProcessorMigrationError

    with pytest.raises(ProcessorMigrationError, match="policy_preprocessor.json' not found"):  # LeRobot's own error
        make_pre_post_processors(policy.config, pretrained_path=str(tmp_path / "c"))


def test_inf_observation_never_reaches_the_robot():
    policy = DdpmHeadPolicy(make_config()).eval()
    obs = {"observation.state": torch.zeros(1, 4), "observation.environment_state": torch.tensor([[float("inf"), 0.0]])}
    with pytest.raises(ValueError, match="'observation.environment_state' contains NaN or inf"):
        policy.select_action(obs)
    assert len(policy._queues["action"]) == 0


@pytest.fixture(scope="module")
def guided_checkpoint(tmp_path_factory):
    """A checkpoint trained with condition dropout on the whole observation (guidance_condition='observation')."""
    path = tmp_path_factory.mktemp("guided")
    DdpmHeadPolicy(make_config(condition_dropout_prob=0.1)).save_pretrained(path)
    return path


def evaluate(checkpoint, meta, *overrides):
    """What `lerobot-eval --policy.path=<checkpoint> --policy.<field>=...` does: overrides applied while parsing
    the checkpoint's config.json, then make_policy loads the weights."""
    cfg = PreTrainedConfig.from_pretrained(checkpoint, cli_overrides=list(overrides))
    cfg.pretrained_path = checkpoint
    return make_policy(cfg, ds_meta=meta)


def test_guidance_condition_other_than_trained_is_refused_at_loading(guided_checkpoint, tmp_path):
    meta = toy_meta(tmp_path)
    with pytest.raises(
        ValueError,
        match=r"^checkpoint .* was trained with `guidance_condition`='observation' but the "
        r"config asks for 'goal'; guidance_condition is fixed at training time: drop "
        r"the override \(or pass --policy.guidance_condition=observation\)",
    ) as e:
        evaluate(guided_checkpoint, meta, "--guidance_condition=goal", "--guidance_scale=2")
    assert "\n" not in str(e.value)
    policy = evaluate(guided_checkpoint, meta, "--guidance_scale=2", "--num_inference_steps=4")  # sampler fields: fine
    assert policy.config.guidance_scale == 2 and policy.model.drop_mask.all()


def test_guidance_on_a_checkpoint_trained_without_dropout_is_refused_at_loading(checkpoint, tmp_path):
    # the config alone accepts it when the dropout probability is overridden too; ∅ was never trained
    with pytest.raises(
        ValueError,
        match=r"trained with `condition_dropout_prob`=0, so it has no unconditional model "
        r"and `guidance_scale`=3.0 cannot work; use --policy.guidance_scale=1",
    ):
        evaluate(checkpoint, toy_meta(tmp_path), "--guidance_scale=3", "--condition_dropout_prob=0.1")


@pytest.mark.parametrize(
    "override", ["--prediction_type=epsilon", "--beta_schedule=linear", "--num_train_timesteps=50"]
)
def test_schedule_and_target_other_than_trained_are_refused_at_loading(checkpoint, tmp_path, override):
    field, value = override[2:].split("=")
    with pytest.raises(
        ValueError, match=rf"trained with `{field}`=.* but the config asks for '?{value}'?; {field} is fixed"
    ):
        evaluate(checkpoint, toy_meta(tmp_path), override)

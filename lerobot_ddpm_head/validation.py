"""Checks of what a user hands ``ddpm_head`` from outside: a dataset's features and stats, a checkpoint.

Each check raises one line naming the problem, the offending value and the fix, before any training
step runs (LeRobot's own behaviour for these inputs is a size-mismatch traceback from deep inside torch,
or silently skipping normalisation). Config *fields* are checked in ``DdpmHeadConfig._validate_fields``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import torch
from lerobot.configs import NormalizationMode, PreTrainedConfig

logger = logging.getLogger(__name__)

PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")
STATS_NEEDED = {NormalizationMode.MIN_MAX: ("min", "max"), NormalizationMode.MEAN_STD: ("mean", "std")}


def check_config_type(config: PreTrainedConfig) -> None:
    """`DdpmHeadPolicy.from_pretrained(<checkpoint of another policy type>)` hands us that type's config."""
    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig

    if not isinstance(config, DdpmHeadConfig):
        kind = getattr(config, "type", type(config).__name__)
        raise TypeError(
            f"ddpm_head got a config of policy type {kind!r} ({type(config).__name__}); that checkpoint is not a "
            f"ddpm_head checkpoint: load it with lerobot's make_policy / --policy.path (which picks {kind!r}), "
            "or train ddpm_head with --policy.type=ddpm_head."
        )


def check_dataset_features(config, dataset_meta) -> None:
    """The dataset's shapes must be the ones the (possibly pretrained) config was built for.

    LeRobot's `make_policy` always takes the action feature from the dataset but keeps a checkpoint's
    input features, so fine-tuning on a dataset of another shape would otherwise fail at weight loading
    (action) or at the first forward (images/state) with a bare shape error.
    """
    from lerobot.utils.feature_utils import dataset_to_policy_features

    features = dataset_to_policy_features(dataset_meta.features)
    for key, ft in {**(config.input_features or {}), **(config.output_features or {})}.items():
        if key not in features and key in (config.image_features or {}):
            cameras = sorted(k for k, f in features.items() if f.type.value == "VISUAL")
            raise ValueError(
                f"the policy expects the camera {key!r} (shape {tuple(ft.shape)}), which the dataset "
                f"{getattr(dataset_meta, 'repo_id', '')!r} lacks (its cameras: {cameras}); record that camera, map one "
                f'onto it with --rename_map=\'{{"{cameras[0] if cameras else "observation.images.<name>"}": "{key}"}}\', '
                "or train from scratch with --policy.type=ddpm_head."
            )
        if key not in features:
            raise ValueError(
                f"the policy expects the feature {key!r} (shape {tuple(ft.shape)}), which the dataset "
                f"{getattr(dataset_meta, 'repo_id', '')!r} lacks (it has {sorted(k for k in features if '.' in k or k == 'action')}); "
                "use a dataset with that feature, map one onto it with --rename_map, or train from scratch with --policy.type=ddpm_head."
            )
        if tuple(features[key].shape) != tuple(ft.shape):
            if len(ft.shape) == 3 and config.resize_shape is not None and features[key].shape[0] == ft.shape[0]:
                continue  # the encoder resizes every frame to resize_shape first
            hint = (
                "set --policy.resize_shape='[H,W]' when training from scratch, or record the images at the checkpoint's "
                "size (e.g. --env.observation_height/--env.observation_width)"
                if len(ft.shape) == 3
                else "the checkpoint was trained for another robot/task: train from scratch with --policy.type=ddpm_head"
            )
            raise ValueError(
                f"feature {key!r} is {tuple(features[key].shape)} in the dataset but the policy was built for "
                f"{tuple(ft.shape)}; {hint}."
            )


def check_observation_keys(config, keys, batch: Mapping[str, Any], caller: str) -> None:
    """Every input the policy was trained with must be in the observation, cameras named with the fix."""
    missing = [k for k in keys if k not in batch]
    if not missing:
        return
    key = missing[0]
    have = sorted(k for k in batch if k.startswith("observation."))
    if key in (config.image_features or {}):
        cameras = [k for k in have if k.startswith("observation.image")]
        source = cameras[0] if cameras else "observation.images.<name>"
        raise ValueError(
            f"{caller}: the policy was trained with the camera {key!r}, which the observation lacks (it has {have}); "
            f"render that camera in the env, or map the env's camera onto it with "
            f'--rename_map=\'{{"{source}": "{key}"}}\'.'
        )
    raise ValueError(
        f"{caller}: the policy was trained with the input {key!r}, which the observation lacks (it has {have}); "
        f'give the observation that key, or map one onto it with --rename_map=\'{{"<key>": "{key}"}}\'.'
    )


def check_image_size(config, key: str, frame_shape: tuple[int, ...]) -> None:
    """A camera frame (C, H, W) must have the trained size, unless the encoder resizes (``resize_shape``)."""
    trained = tuple(config.input_features[key].shape)
    if tuple(frame_shape) == trained or (config.resize_shape is not None and frame_shape[:1] == trained[:1]):
        return
    _, h, w = trained
    raise ValueError(
        f"camera {key!r} gives frames of shape {tuple(frame_shape)} but the policy was trained on {trained}; render the "
        f"env at the trained size (--env.observation_height={h} --env.observation_width={w}), or train with "
        f"--policy.resize_shape='[{h},{w}]' so that frames of any size are resized."
    )


def check_stats(config, stats: Mapping[str, Mapping[str, Any]] | None) -> None:
    """Every normalised feature needs finite stats; LeRobot silently skips a feature whose stats are missing.

    Degenerate ranges (min == max, std == 0) are allowed, with a warning: LeRobot 0.6.1 replaces the zero
    denominator by eps = 1e-8, so a constant training value maps to -1 (MIN_MAX) and an inference value off by
    δ to about 2e8·δ. For actions this is harmless (unnormalising gives the constant back).
    """
    if stats is None:
        return
    features = {**(config.input_features or {}), **(config.output_features or {})}
    for key, ft in features.items():
        mode = config.normalization_mapping.get(ft.type.value, NormalizationMode.IDENTITY)
        needed = STATS_NEEDED.get(mode)
        if needed is None:
            continue
        have = stats.get(key) or {}
        absent = [s for s in needed if s not in have]
        if absent:
            raise ValueError(
                f"dataset stats lack {absent} for {key!r}, which {mode.value} normalisation needs (LeRobot would "
                "silently leave it unnormalised); recompute the dataset's stats (meta/stats.json, e.g. "
                "lerobot.datasets.compute_stats) or set --policy.normalization_mapping to IDENTITY for "
                f"{ft.type.value}."
            )
        values = {s: torch.as_tensor(have[s], dtype=torch.float64) for s in needed}
        for s, v in values.items():
            if not bool(torch.isfinite(v).all()):
                raise ValueError(
                    f"dataset stats '{s}' of {key!r} contain NaN or inf ({v.tolist()}); recompute the dataset's stats."
                )
        lo, hi = values[needed[0]], values[needed[1]]
        if mode is NormalizationMode.MIN_MAX:
            if bool((lo > hi).any()):
                raise ValueError(
                    f"dataset stats of {key!r} have min > max ({lo.tolist()} > {hi.tolist()}); recompute the dataset's stats."
                )
            flat = (hi - lo) == 0
        else:
            if bool((hi < 0).any()):
                raise ValueError(
                    f"dataset stats of {key!r} have a negative std ({hi.tolist()}); recompute the dataset's stats."
                )
            flat = hi == 0
        if bool(flat.any()) and ft.type.value != "ACTION":
            dims = torch.nonzero(flat.flatten()).flatten().tolist()
            logger.warning(
                "%r is constant in the dataset at dims %s (%s range 0): LeRobot normalises with eps=1e-8 there, so "
                "any other value at inference becomes huge; drop those dims or make sure they stay constant.",
                key,
                dims[:10],
                mode.value,
            )


# Fields that define what the trained network computes, so that another value at loading (e.g. a
# `lerobot-eval --policy.path=ckpt --policy.<field>=...` override) would silently misuse the weights.
# Network sizes are not listed: another size fails the tensor shape check below anyway.
TRAINED_FIELDS = (
    "prediction_type",
    "beta_schedule",
    "num_train_timesteps",
    "beta_start",
    "beta_end",
    "n_obs_steps",
    "horizon",
)


def check_trained_fields(config, saved: Mapping[str, Any], folder) -> None:
    """Refuse, in one line, a loaded config that contradicts the training-time fields saved in `config.json`.

    LeRobot applies `--policy.*` overrides while it parses the checkpoint's config.json
    (`PreTrainedConfig.from_pretrained` → `draccus.parse(cls, config.json, args=cli_overrides)`): the config's
    `__post_init__` sees only the merged result and cannot tell an override from the trained value. The
    weights are loaded next to that config.json, so this check runs at loading, before any action is taken.
    Fields missing from an older config.json are not checked.

    * ``guidance_condition``: which part of c was replaced by ∅ in training; another value feeds the
      unconditional branch an input it never saw. Checked only when the checkpoint was trained with condition
      dropout (otherwise no unconditional branch exists and the field has had no effect).
    * ``guidance_scale`` != 1 on a checkpoint trained with ``condition_dropout_prob`` = 0: ∅ was never
      trained (the config alone accepts it when the dropout probability is overridden too).
    * :data:`TRAINED_FIELDS`: the noise schedule, the prediction target and the chunk layout.
    """
    from lerobot_ddpm_head.schedule import BetaSchedule

    def refuse(name: str, trained: Any, asked: Any, fix: str) -> None:
        raise ValueError(
            f"checkpoint {folder} was trained with `{name}`={trained!r} but the config asks for {asked!r}; "
            f"{name} is fixed at training time: {fix}."
        )

    trained_dropout = saved.get("condition_dropout_prob")
    trained_condition = saved.get("guidance_condition")
    if trained_dropout and trained_condition is not None and config.guidance_condition != trained_condition:
        refuse(
            "guidance_condition", trained_condition, config.guidance_condition,
            f"drop the override (or pass --policy.guidance_condition={trained_condition}); "
            "for another condition train a new policy",
        )  # fmt: skip
    if trained_dropout == 0 and config.guidance_scale != 1.0:
        raise ValueError(
            f"checkpoint {folder} was trained with `condition_dropout_prob`=0, so it has no unconditional model and "
            f"`guidance_scale`={config.guidance_scale} cannot work; use --policy.guidance_scale=1, or train (or "
            "fine-tune, with guidance_scale=1) with --policy.condition_dropout_prob=0.1."
        )
    for name in TRAINED_FIELDS:
        if name not in saved:
            continue
        trained, asked = saved[name], getattr(config, name)
        if name == "beta_schedule":  # "cosine" is an alias of "squaredcos_cap_v2"
            same = BetaSchedule.parse(trained) is BetaSchedule.parse(asked)
        elif name in ("beta_start", "beta_end"):  # ignored by the cosine schedule
            same = BetaSchedule.parse(config.beta_schedule) is BetaSchedule.SQUAREDCOS_CAP_V2 or float(trained) == asked
        else:
            same = trained == asked
        if not same:
            refuse(
                name, trained, asked, f"drop the override (or pass --policy.{name}={trained}), or train a new policy"
            )


def load_checked_state_dict(policy: torch.nn.Module, model_file: str, device: str) -> None:
    """Load `model_file` into `policy`, refusing shape mismatches and foreign checkpoints with one line.

    A checkpoint trained without EMA (no ``ema_model.*`` tensors) loaded into a config with ``use_ema=true``
    gets its EMA copy initialised from the loaded weights instead of keeping random ones.
    """
    import json
    from pathlib import Path

    from safetensors.torch import load_file

    folder = Path(model_file).parent
    saved = folder / "config.json"
    if saved.is_file():  # name the field or feature that differs, rather than a tensor deep in the network
        saved_config = json.loads(saved.read_text())
        check_trained_fields(policy.config, saved_config, folder)
        saved_features = {**saved_config.get("input_features", {}), **saved_config.get("output_features", {})}
        for key, ft in {**policy.config.input_features, **policy.config.output_features}.items():
            if key in saved_features and tuple(saved_features[key]["shape"]) != tuple(ft.shape):
                raise ValueError(
                    f"checkpoint {folder} was trained with {key!r} of shape {tuple(saved_features[key]['shape'])} but "
                    f"this dataset/config has {tuple(ft.shape)}; fine-tune only on data of the same shapes, or train "
                    "from scratch with --policy.type=ddpm_head."
                )
    missing_processors = [n for n in PROCESSOR_FILES if not (folder / n).is_file()]
    if missing_processors:
        logger.warning(
            "checkpoint %s lacks %s, so lerobot-eval / --policy.path cannot normalise its inputs (LeRobot then "
            "suggests a migration script, which is not the fix): copy them from the lerobot-train checkpoint folder "
            "(checkpoints/<step>/pretrained_model), or rebuild them with make_ddpm_head_pre_post_processors(config, "
            "dataset_stats) and save_pretrained(folder).",
            folder,
            missing_processors,
        )
    loaded = load_file(model_file, device=device)
    own = policy.state_dict()
    for key, tensor in loaded.items():
        if key in own and tuple(own[key].shape) != tuple(tensor.shape):
            raise ValueError(
                f"checkpoint {model_file} does not fit this config: {key!r} is {tuple(tensor.shape)} in the "
                f"checkpoint but {tuple(own[key].shape)} here (a different action/state/image dimension or network "
                "size than it was trained with); use the checkpoint's own config, or train from scratch."
            )
    online = [k for k in own if not k.startswith("ema_model.") and k not in ("ema_step", "train_rng_state")]
    missing = [k for k in online if k not in loaded]
    unexpected = [k for k in loaded if k not in own and not k.startswith("ema_model.")]
    if missing or unexpected:
        raise ValueError(
            f"checkpoint {model_file} is not a ddpm_head checkpoint of this architecture: {len(missing)} tensors "
            f"missing (e.g. {missing[:2]}), {len(unexpected)} unexpected (e.g. {unexpected[:2]}); "
            "check --policy.path and that config.json belongs to these weights."
        )
    policy.load_state_dict(loaded, strict=False)
    ema = getattr(policy, "ema_model", None)
    if ema is not None and not any(k.startswith("ema_model.") for k in loaded):
        logger.warning("checkpoint %s has no EMA weights; the EMA starts from the loaded weights.", model_file)
        ema.load_state_dict(policy.model.state_dict())

"""Expert rollouts -> LeRobotDataset v3, through LeRobot's writer: create/resume -> add_frame -> save_episode
-> finalize.

Three small parts, as Minari's DataCollector splits its work: :func:`~lerobot_ddpm_head.recording.rollout.rollout`
yields an episode's steps, :func:`~lerobot_ddpm_head.recording.dataset.build_frame` turns a step into a frame,
and :func:`~lerobot_ddpm_head.recording.dataset.open_dataset` prepares the root (create, refuse, overwrite or
append); the Minari importer uses the same frame builder and root preparation. Frames hold the EnvConfig's
features plus ``next.reward``, ``next.success``, ``next.done`` and ``episode_seed`` (the ``reset(seed=...)``
of the episode, so that it can be replayed bit for bit). The recorded action is the one executed (expert +
optional noise, clipped to [-1, 1]).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_ddpm_head.envs.configs import _RoboticsEnvConfig, config_for_task
from lerobot_ddpm_head.experts import Expert, make_expert
from lerobot_ddpm_head.recording.dataset import (
    EXTRA_FEATURES,
    DatasetExistsError,
    build_frame,
    dataset_features,
    drop_partial_episode,
    next_seed,
    open_dataset,
    sigint_deferred,
)
from lerobot_ddpm_head.recording.rollout import rollout

log = logging.getLogger(__name__)
__all__ = [
    "EXTRA_FEATURES",
    "DatasetExistsError",
    "RecordingSummary",
    "dataset_features",
    "record_dataset",
    "resolve_expert",
]


@dataclass
class RecordingSummary:
    attempted: int = 0
    successes: int = 0
    saved: int = 0
    frames: int = 0
    seconds: float = 0.0
    interrupted: bool = False
    routes: dict = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.attempted, 1)

    def line(self) -> str:
        fps = self.frames / max(self.seconds, 1e-9)
        return (
            f"{self.saved} episodes saved ({self.frames} frames, {fps:.0f} frames/s); expert success "
            f"{self.successes}/{self.attempted} = {100 * self.success_rate:.1f}%"
            + ("; interrupted (the partial episode was dropped)" if self.interrupted else "")
        )


def _resolve_config(env, **cfg_kwargs) -> _RoboticsEnvConfig:
    if isinstance(env, _RoboticsEnvConfig):
        if cfg_kwargs:
            raise TypeError(f"pass config options {sorted(cfg_kwargs)} inside the EnvConfig, not beside it.")
        return env
    if isinstance(env, str):
        return config_for_task(env, **cfg_kwargs)
    raise TypeError(f"env must be a task name or one of our EnvConfigs, got {type(env).__name__}.")


def resolve_expert(task: str, expert) -> Expert:
    if isinstance(expert, Expert):
        return expert
    exp = make_expert(task)
    if expert not in (None, "auto") and expert != exp.name:
        raise ValueError(
            f"Expert {expert!r} does not exist for {task}: its expert is {exp.name!r} (or leave --expert unset)."
        )
    return exp


def _record_episode(
    ds, env, exp: Expert, cfg, ep_seed: int, action_noise: float, record_noisy: bool, task: str
) -> tuple[int, bool]:
    """Roll out one episode into ``ds``'s episode buffer (not saved yet); returns ``(frames, success)``."""
    n_frames = 0
    for step in rollout(env, exp, ep_seed, action_noise=action_noise, record_noisy=record_noisy):
        ds.add_frame(
            build_frame(
                cfg,
                step.obs,
                step.action,
                reward=step.reward,
                success=step.info["is_success"],
                done=step.done,
                episode_seed=ep_seed,
                task=task,
            )
        )
        n_frames += 1
    return n_frames, bool(step.info["is_success"])


def _keep_or_drop(ds, summary: RecordingSummary, exp: Expert, n_frames: int, success: bool, only_success: bool) -> bool:
    """Count the attempt; save the buffered episode (Ctrl-C held meanwhile) or discard it. True if saved."""
    summary.attempted += 1
    summary.successes += success
    route = exp.info().get("route")
    if isinstance(route, str):
        summary.routes[route] = summary.routes.get(route, 0) + 1
    if only_success and not success:
        ds.clear_episode_buffer()
        return False
    with sigint_deferred():
        ds.save_episode()
        summary.saved += 1
        summary.frames += n_frames
    return True


def record_dataset(
    env: str | _RoboticsEnvConfig,
    expert: str | Expert | None = None,
    n_episodes: int = 10,
    root: str | Path | None = None,
    repo_id: str | None = None,
    *,
    seed: int | None = None,
    only_success: bool = False,
    action_noise: float = 0.0,
    record_noisy_actions: bool = True,
    overwrite: bool = False,
    append: bool = False,
    max_attempts: int | None = None,
    use_videos: bool = True,
    video_codec: str = "av1",
    push_to_hub: bool = False,
    private: bool = False,
    progress: bool = True,
    summary: RecordingSummary | None = None,
    **cfg_kwargs,
):
    """Roll out ``expert`` on ``env`` for ``n_episodes`` seeds and write a LeRobotDataset.

    Args:
        env: a task name (``"FetchPush-v4"``, ``"PointMaze_Ring-v3"`` ...; ``cfg_kwargs`` such as
            ``obs_type="pixels_state"`` build its EnvConfig) or one of our EnvConfigs.
        expert: ``None``/``"auto"`` (the task's expert), an expert name, or an :class:`Expert`.
        n_episodes: episodes to save (with ``only_success``, successful ones; at most ``max_attempts``
            rollouts, default ``4 * n_episodes``).
        root, repo_id: where to write (default repo_id ``local/<task>``; default root
            ``$HF_LEROBOT_HOME/<repo_id>``).
        seed: the first episode's ``reset`` seed; episode i uses ``seed + i`` (default 0, or one past the
            largest recorded seed when appending).
        action_noise: std of Gaussian noise added to the expert's actions before the env executes them.
        record_noisy_actions: record the executed (noisy) action; False records the expert's clean action
            for every state the noise led to (DART-style demonstrations of recovering from off-course states).
        overwrite / append: what to do when ``root`` holds a dataset (default: refuse).
        use_videos / video_codec: camera frames as video (compressed with ``"av1"``, LeRobot's default, or
            ``"lossless"``, H.264 4:4:4 CRF 0 for small markers) or as PNG images.
        push_to_hub: upload with ``LeRobotDataset.push_to_hub`` after finalising.

    Returns the finalised LeRobotDataset (reload it with ``LeRobotDataset(repo_id, root=root)`` to read).
    On Ctrl-C the partial episode is dropped, the dataset finalised, and KeyboardInterrupt re-raised.
    """
    import time

    from lerobot.utils.constants import HF_LEROBOT_HOME
    from tqdm.auto import tqdm

    if overwrite and append:
        raise ValueError("overwrite and append exclude each other: choose one.")
    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes} must be >= 1.")
    if action_noise < 0:
        raise ValueError(f"action_noise={action_noise} must be >= 0 (a standard deviation).")
    cfg = _resolve_config(env, **cfg_kwargs)
    exp = resolve_expert(cfg.task, expert)
    repo_id = repo_id or f"local/{cfg.task}"
    root = Path(root) if root is not None else HF_LEROBOT_HOME / repo_id
    ds = open_dataset(
        cfg,
        dataset_features(cfg, use_videos=use_videos),
        repo_id,
        root,
        overwrite=overwrite,
        append=append,
        use_videos=use_videos,
        video_codec=video_codec,
    )
    if seed is None:
        seed = next_seed(root) if append else 0
    max_attempts = max_attempts or (4 * n_episodes if only_success else n_episodes)
    summary = summary if summary is not None else RecordingSummary()
    gym_env = cfg.make()
    task_string = gym_env.get_wrapper_attr("task_description")
    bar = tqdm(total=n_episodes, desc=f"record {cfg.task}", unit="ep", disable=not progress)
    t0 = time.perf_counter()
    try:
        while summary.saved < n_episodes and summary.attempted < max_attempts:
            ep_seed = seed + summary.attempted
            n_frames, success = _record_episode(
                ds, gym_env, exp, cfg, ep_seed, action_noise, record_noisy_actions, task_string
            )
            if _keep_or_drop(ds, summary, exp, n_frames, success, only_success):
                bar.update(1)
            bar.set_postfix(success=f"{100 * summary.success_rate:.0f}%", tried=summary.attempted)
    except KeyboardInterrupt:
        summary.interrupted = True
        drop_partial_episode(ds)
        raise
    finally:
        bar.close()
        ds.finalize()
        gym_env.close()
        summary.seconds = time.perf_counter() - t0
        log.info("%s -> %s: %s", cfg.task, root, summary.line())
    if summary.saved < n_episodes:
        log.warning(
            "only %d of %d episodes were successful within %d attempts", summary.saved, n_episodes, max_attempts
        )
    if push_to_hub:
        ds.push_to_hub(private=private)
    return ds

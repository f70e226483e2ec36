"""Expert rollouts -> LeRobotDataset v3, through LeRobot's writer: create/resume -> add_frame -> save_episode
-> finalize.

Every frame holds the EnvConfig's features (``observation.state``, ``observation.environment_state``,
``action``[, ``observation.image``]) plus ``next.reward``, ``next.success``, ``next.done`` and
``episode_seed`` (the ``reset(seed=...)`` of its episode, so an episode can be replayed bit for bit).
The recorded action is the one executed (expert + optional noise, clipped to [-1, 1]).
"""

from __future__ import annotations

import logging
import shutil
import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_ddpm_head.envs.configs import _RoboticsEnvConfig, config_for_task
from lerobot_ddpm_head.experts.base import Expert, make_expert

log = logging.getLogger(__name__)
EXTRA_FEATURES = {
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "episode_seed": {"dtype": "int64", "shape": (1,), "names": None},
}


class DatasetExistsError(FileExistsError):
    pass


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
        return (f"{self.saved} episodes saved ({self.frames} frames, {fps:.0f} frames/s); expert success "
                f"{self.successes}/{self.attempted} = {100 * self.success_rate:.1f}%"
                + ("; interrupted (the partial episode was dropped)" if self.interrupted else ""))


@contextmanager
def _sigint_deferred():
    """Hold Ctrl-C while LeRobot writes an episode (an interrupt inside save_episode leaves a broken buffer);
    re-raise it as KeyboardInterrupt once the episode is on disk."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _drop_partial_episode(ds) -> None:
    try:
        pending = ds.has_pending_frames()
    except KeyError:  # a buffer left half-reset
        pending = True
    if pending:
        ds.clear_episode_buffer()


def dataset_features(cfg: _RoboticsEnvConfig, use_videos: bool = True) -> dict:
    return {**cfg.dataset_features(use_videos=use_videos), **EXTRA_FEATURES}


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
        raise ValueError(f"Expert {expert!r} does not exist for {task}: its expert is {exp.name!r} "
                         f"(or leave --expert unset).")
    return exp


def _open_dataset(cfg, features, repo_id, root: Path, overwrite: bool, append: bool, use_videos: bool):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    exists = (root / "meta" / "info.json").exists()
    if exists and append:
        ds = LeRobotDataset.resume(repo_id, root=root)
        have = {k: (v["dtype"], tuple(v["shape"])) for k, v in ds.meta.features.items() if k in features}
        want = {k: (v["dtype"], tuple(v["shape"])) for k, v in features.items()}
        if have != want or ds.meta.fps != cfg.fps:
            ds.finalize()
            raise ValueError(f"cannot append to {root}: it holds features {have} at {ds.meta.fps} fps, this "
                             f"recording writes {want} at {cfg.fps} fps; use another --root.")
        return ds
    if root.exists() and any(root.iterdir()):
        if not overwrite:
            raise DatasetExistsError(f"{root} already exists: pass overwrite=True (--overwrite) to replace it "
                                     f"or append=True (--append) to add episodes.")
        shutil.rmtree(root)
    return LeRobotDataset.create(repo_id=repo_id, fps=cfg.fps, features=features, root=root,
                                 robot_type=cfg.family, use_videos=use_videos)


def _next_seed(root: Path) -> int:
    """One past the largest ``episode_seed`` already in the dataset's parquet files (0 if none)."""
    import pyarrow.parquet as pq

    best = -1
    for f in sorted((root / "data").rglob("*.parquet")):
        col = pq.read_table(f, columns=["episode_seed"]).column("episode_seed").to_pylist()
        best = max([best] + [int(v[0] if isinstance(v, list) else v) for v in col])
    return best + 1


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
    overwrite: bool = False,
    append: bool = False,
    max_attempts: int | None = None,
    use_videos: bool = True,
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
        action_noise: std of Gaussian noise added to expert actions (the noisy action is recorded).
        overwrite / append: what to do when ``root`` holds a dataset (default: refuse).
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
    features = dataset_features(cfg, use_videos=use_videos)
    ds = _open_dataset(cfg, features, repo_id, root, overwrite, append, use_videos)
    if seed is None:
        seed = _next_seed(root) if append else 0
    max_attempts = max_attempts or (4 * n_episodes if only_success else n_episodes)
    summary = summary if summary is not None else RecordingSummary()
    gym_env = cfg.make()
    task_string = gym_env.get_wrapper_attr("task_description")
    bar = tqdm(total=n_episodes, desc=f"record {cfg.task}", unit="ep", disable=not progress)
    t0 = time.perf_counter()
    try:
        while summary.saved < n_episodes and summary.attempted < max_attempts:
            ep_seed = seed + summary.attempted
            rng = np.random.default_rng(ep_seed)
            obs, info = gym_env.reset(seed=ep_seed)
            exp.reset(gym_env, obs, rng)
            n_frames = 0
            while True:
                action = exp.act(obs)
                if action_noise > 0:
                    action = action + rng.normal(0.0, action_noise, size=action.shape)
                action = np.clip(action, -1.0, 1.0).astype(np.float32)
                next_obs, reward, terminated, truncated, info = gym_env.step(action)
                done = bool(terminated or truncated)
                frame = {"observation.state": obs["agent_pos"],
                         "observation.environment_state": obs["environment_state"],
                         "action": action,
                         "next.reward": np.array([reward], dtype=np.float32),
                         "next.success": np.array([info["is_success"]], dtype=bool),
                         "next.done": np.array([done], dtype=bool),
                         "episode_seed": np.array([ep_seed], dtype=np.int64),
                         "task": task_string}
                if cfg.camera:
                    frame["observation.image"] = obs["pixels"]
                ds.add_frame(frame)
                n_frames += 1
                obs = next_obs
                if done:
                    break
            summary.attempted += 1
            success = bool(info["is_success"])
            summary.successes += success
            route = exp.info().get("route")
            if isinstance(route, str):
                summary.routes[route] = summary.routes.get(route, 0) + 1
            if success or not only_success:
                with _sigint_deferred():
                    ds.save_episode()
                    summary.saved += 1
                    summary.frames += n_frames
                bar.update(1)
            else:
                ds.clear_episode_buffer()
            bar.set_postfix(success=f"{100 * summary.success_rate:.0f}%", tried=summary.attempted)
    except KeyboardInterrupt:
        summary.interrupted = True
        _drop_partial_episode(ds)
        raise
    finally:
        bar.close()
        ds.finalize()
        gym_env.close()
        summary.seconds = time.perf_counter() - t0
        log.info("%s -> %s: %s", cfg.task, root, summary.line())
    if summary.saved < n_episodes:
        log.warning("only %d of %d episodes were successful within %d attempts", summary.saved, n_episodes,
                    max_attempts)
    if push_to_hub:
        ds.push_to_hub(private=private)
    return ds

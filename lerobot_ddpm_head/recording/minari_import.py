"""``ddpm-head-import-minari``: convert a Minari dataset into a LeRobotDataset with our observation mapping.

    ddpm-head-import-minari D4RL/pointmaze/umaze-v2 --root data/umaze --repo-id me/umaze
    ddpm-head-import-minari /path/to/minari/dataset/folder --root data/x

The dataset's env id (``FetchPush-v4``, ``PointMaze_UMaze-v3``, ``AdroitHandDoor-v1``, ``FrankaKitchen-v1``)
picks the env type, so the features are exactly what ``lerobot-eval --env.type=... --env.task=...`` feeds
the policy. A PointMaze dataset whose maze differs from the named layout becomes ``PointMaze_Custom-v3``
with its ``maze_map`` (the printed eval command then carries ``--env.maze_map``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


class UnmappableDatasetError(ValueError):
    pass


def load_minari(dataset: str | Path):
    """A MinariDataset from a local id (under ``MINARI_DATASETS_PATH``) or a dataset folder; never downloads."""
    import minari
    from minari.dataset.minari_dataset import MinariDataset

    path = Path(dataset)
    if path.exists():
        data = path / "data" if (path / "data").is_dir() else path
        return MinariDataset(data)
    try:
        return minari.load_dataset(str(dataset), download=False)
    except FileNotFoundError as e:
        raise FileNotFoundError(
            f"Minari dataset {str(dataset)!r} is not a folder nor a local id under "
            f"MINARI_DATASETS_PATH ({e}): download it first (`minari download {dataset}`) "
            f"or pass its folder."
        ) from None


def config_for_minari(mds, task: str | None = None):
    """The EnvConfig matching a Minari dataset's env spec (or ``task``), checked against its spaces."""
    from lerobot_ddpm_head.envs.families import all_tasks, family_of_task

    env_spec = mds.spec.env_spec
    env_id = task or (env_spec.id if env_spec is not None else None)
    if env_id is None:
        raise UnmappableDatasetError(
            f"Minari dataset {mds.spec.dataset_id!r} records no env spec: pass --task "
            f"(e.g. FetchPush-v4) to say which env it comes from."
        )
    env_id = env_id.split("/")[-1]
    fam = family_of_task(env_id)
    if fam is None:
        raise UnmappableDatasetError(
            f"Minari dataset {mds.spec.dataset_id!r} comes from env {env_id!r}, which "
            f"has no env type here: pass --task with one of {', '.join(all_tasks())} if "
            f"its observations match."
        )
    kwargs = dict(env_spec.kwargs) if env_spec is not None else {}
    env_id, cfg_kwargs = fam.from_minari(env_id, kwargs) if fam.from_minari else (env_id, {})
    cfg = fam.config_cls(task=env_id, **cfg_kwargs)
    _check_spaces(mds, cfg)
    return cfg


def _check_spaces(mds, cfg) -> None:
    import gymnasium as gym

    spec = cfg.spec
    space = mds.observation_space
    need: dict[str, int] = {}
    for s in spec.agent_pos + spec.environment_state:
        need[s.source] = max(need.get(s.source, 0), s.start + len(s.names))
    for source, n in need.items():
        sub = space if source == "flat" else (space.spaces.get(source) if isinstance(space, gym.spaces.Dict) else None)
        if not isinstance(sub, gym.spaces.Box) or len(sub.shape) != 1 or sub.shape[0] < n:
            got = sub if sub is not None else space
            raise UnmappableDatasetError(
                f"cannot map observations of {mds.spec.dataset_id!r} to {cfg.type}/{cfg.task}: needs "
                f"{'a flat Box' if source == 'flat' else repr(source)} with >= {n} dims, the dataset has {got}; "
                f"pass --task naming the env it was recorded in."
            )
    act = mds.action_space
    if not isinstance(act, gym.spaces.Box) or act.shape != (spec.action_dim,):
        raise UnmappableDatasetError(
            f"cannot map actions of {mds.spec.dataset_id!r}: {cfg.task} takes Box"
            f"({spec.action_dim},), the dataset has {act}; pass --task naming its env."
        )


def _success(ep, cfg, t: int) -> bool:
    infos = ep.infos or {}
    for key in ("is_success", "success"):
        if key in infos:
            return bool(np.asarray(infos[key])[t + 1].any())  # infos are N+1 long (reset first)
    return bool(ep.terminations[t]) and cfg.env_family.terminates_on_success


def _episode_frames(ep, cfg, task: str):
    """The frames of one Minari episode (observations are N+1 long: the last one is not a frame)."""
    from lerobot_ddpm_head.envs.wrappers import map_observation
    from lerobot_ddpm_head.recording.dataset import build_frame

    obs_at = (
        (lambda t: {k: v[t] for k, v in ep.observations.items()})
        if isinstance(ep.observations, dict)
        else (lambda t: ep.observations[t])
    )
    for t in range(len(ep.actions)):
        yield build_frame(
            cfg,
            map_observation(obs_at(t), cfg.spec),
            ep.actions[t],
            reward=ep.rewards[t],
            success=_success(ep, cfg, t),
            done=bool(ep.terminations[t] or ep.truncations[t]),
            episode_seed=-1,
            task=task,
        )


def import_minari(
    dataset: str | Path,
    root: str | Path,
    repo_id: str | None = None,
    *,
    task: str | None = None,
    overwrite: bool = False,
    max_episodes: int | None = None,
    progress: bool = True,
):
    """Convert a Minari dataset to a LeRobotDataset at ``root``; returns ``(LeRobotDataset, EnvConfig)``."""
    from tqdm.auto import tqdm

    from lerobot_ddpm_head.recording.dataset import dataset_features, open_dataset

    mds = load_minari(dataset)
    cfg = config_for_minari(mds, task)
    repo_id = repo_id or f"local/{mds.spec.dataset_id.replace('/', '_')}"
    ds = open_dataset(
        cfg,
        dataset_features(cfg, use_videos=False),
        repo_id,
        Path(root),
        overwrite=overwrite,
        append=None,
        use_videos=False,
    )
    n = mds.total_episodes if max_episodes is None else min(max_episodes, mds.total_episodes)
    try:
        for ep in tqdm(mds.iterate_episodes(), total=n, desc=f"import {mds.spec.dataset_id}", disable=not progress):
            if ds.num_episodes >= n:
                break
            for frame in _episode_frames(ep, cfg, mds.spec.dataset_id):
                ds.add_frame(frame)
            ds.save_episode()
    finally:
        ds.finalize()
    return ds, cfg


def eval_command(cfg) -> str:
    cmd = f"lerobot-eval --policy.path=<trained policy> --env.type={cfg.type} --env.task={cfg.task}"
    if getattr(cfg, "maze_map", None) is not None:
        cmd += f" --env.maze_map='{json.dumps(cfg.maze_map)}'"
    return cmd


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="ddpm-head-import-minari",
        description="Convert a Minari dataset (local id or folder) into a LeRobotDataset "
        "with the observation mapping of the matching --env.type.",
    )
    p.add_argument("dataset", help="Minari dataset id under MINARI_DATASETS_PATH, or a dataset folder")
    p.add_argument("--root", required=True, help="output LeRobotDataset folder")
    p.add_argument("--repo-id", default=None, help="output repo id (default local/<minari id>)")
    p.add_argument("--task", default=None, help="env task to map to (default: the dataset's env id)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    p.add_argument("--max-episodes", type=int, default=None, help="convert at most this many episodes")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from lerobot_ddpm_head.recording.dataset import DatasetExistsError

    try:
        ds, cfg = import_minari(
            a.dataset,
            a.root,
            a.repo_id,
            task=a.task,
            overwrite=a.overwrite,
            max_episodes=a.max_episodes,
            progress=not a.no_progress,
        )
    except (UnmappableDatasetError, DatasetExistsError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{ds.num_episodes} episodes, {ds.num_frames} frames -> {ds.root}\nevaluate with: {eval_command(cfg)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

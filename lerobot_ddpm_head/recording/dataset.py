"""The LeRobotDataset side shared by the recorder and the Minari importer: features, one frame builder,
one root preparation (create / refuse / overwrite / append), and writing episodes safely under Ctrl-C.

Every frame holds the EnvConfig's features (``observation.state``, ``observation.environment_state``,
``action``[, ``observation.image``]; with ``pixels_agent_pos``: ``observation.state``, ``action`` and
``observation.images.<view>``) plus ``next.reward``, ``next.success``, ``next.done`` and
``episode_seed`` (the ``reset(seed=...)`` of its episode, -1 when unknown).
"""

from __future__ import annotations

import shutil
import signal
import threading
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION

EXTRA_FEATURES = {
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "episode_seed": {"dtype": "int64", "shape": (1,), "names": None},
}


class DatasetExistsError(FileExistsError):
    pass


# How camera frames are compressed when they are stored as video. "av1" is LeRobot's default (SVT-AV1, CRF 30,
# 4:2:0 chroma): small files, but it moves a 3-pixel marker's colour by up to 0.57. "lossless" is H.264 at
# CRF 0 with full 4:4:4 chroma: every pixel within 2/255 of the render, decoded as fast as AV1, files twice
# as large (measured in docs/envs_and_recording.md).
VIDEO_CODECS: dict[str, dict] = {
    "av1": {},
    "lossless": {"vcodec": "h264", "pix_fmt": "yuv444p", "crf": 0},
}


def rgb_encoder_config(video_codec: str):
    """LeRobot's ``RGBEncoderConfig`` for a name in :data:`VIDEO_CODECS`."""
    from lerobot.configs.video import RGBEncoderConfig

    if video_codec not in VIDEO_CODECS:
        raise ValueError(f"video_codec={video_codec!r} is not one of {sorted(VIDEO_CODECS)}: pick one of them.")
    return RGBEncoderConfig(**VIDEO_CODECS[video_codec])


def stored_rgb_encoder(meta):
    """The ``RGBEncoderConfig`` a dataset's first video feature was written with (None without videos), so
    that appended episodes are compressed like the ones already there."""
    from lerobot.configs.video import RGBEncoderConfig

    key = next(iter(meta.video_keys), None)
    return None if key is None else RGBEncoderConfig.from_video_info(meta.features[key].get("info"))


def dataset_features(cfg, use_videos: bool = True) -> dict:
    """The EnvConfig's features (after LeRobot's renaming) plus :data:`EXTRA_FEATURES`."""
    return {**cfg.dataset_features(use_videos=use_videos), **EXTRA_FEATURES}


def build_frame(
    cfg,
    obs: Mapping[str, np.ndarray],
    action,
    *,
    reward: float,
    success: bool,
    done: bool,
    episode_seed: int,
    task: str,
) -> dict:
    """One ``add_frame`` dict: the env's observation keys renamed the way ``lerobot-eval`` renames them
    (``cfg.features_map``: ``agent_pos`` -> ``observation.state``, ``pixels`` -> ``observation.image``, a
    dict of views ``pixels/<view>`` -> ``observation.images.<view>`` ...), the executed action, and what
    followed it (``next.*``)."""
    frame = {cfg.features_map[key]: value for key, value in _flat(obs)}
    frame.update(
        {
            ACTION: np.asarray(action, dtype=np.float32),
            "next.reward": np.array([reward], dtype=np.float32),
            "next.success": np.array([success], dtype=bool),
            "next.done": np.array([done], dtype=bool),
            "episode_seed": np.array([episode_seed], dtype=np.int64),
            "task": task,
        }
    )
    return frame


def _flat(obs: Mapping, prefix: str = ""):
    """``{"pixels": {"front": a}}`` -> ``("pixels/front", a)``, the key LeRobot's env configs map from."""
    for key, value in obs.items():
        if isinstance(value, Mapping):
            yield from _flat(value, f"{prefix}{key}/")
        else:
            yield f"{prefix}{key}", value


def prepare_root(root: Path, *, overwrite: bool = False, append: bool = False) -> bool:
    """Make ``root`` ready to write; returns True when an existing dataset there is to be resumed (append).

    An existing non-empty ``root`` is refused unless ``overwrite`` (it is removed) or ``append`` (it holds a
    dataset: ``meta/info.json``)."""
    if overwrite and append:
        raise ValueError("overwrite and append exclude each other: choose one.")
    if append and (root / "meta" / "info.json").exists():
        return True
    if root.exists() and any(root.iterdir()):
        if not overwrite:
            hint = " or append=True (--append) to add episodes" if append is not None else ""
            raise DatasetExistsError(f"{root} already exists: pass overwrite=True (--overwrite) to replace it{hint}.")
        shutil.rmtree(root)
    return False


def open_dataset(
    cfg,
    features: dict,
    repo_id: str,
    root: Path,
    *,
    overwrite: bool = False,
    append: bool | None = False,
    use_videos: bool = True,
    video_codec: str = "av1",
):
    """A writable LeRobotDataset at ``root``: resumed (``append``, after checking that it holds the same
    features at the same fps; new videos use the codec already stored) or created (videos compressed with
    ``video_codec``, a name in :data:`VIDEO_CODECS`). ``append=None``: appending is not offered."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    encoder = rgb_encoder_config(video_codec)
    if prepare_root(root, overwrite=overwrite, append=append):
        ds = LeRobotDataset.resume(
            repo_id, root=root, rgb_encoder=stored_rgb_encoder(LeRobotDatasetMetadata(repo_id, root=root))
        )
        have = {k: (v["dtype"], tuple(v["shape"])) for k, v in ds.meta.features.items() if k in features}
        want = {k: (v["dtype"], tuple(v["shape"])) for k, v in features.items()}
        if have != want or ds.meta.fps != cfg.fps:
            ds.finalize()
            raise ValueError(
                f"cannot append to {root}: it holds features {have} at {ds.meta.fps} fps, this "
                f"recording writes {want} at {cfg.fps} fps; use another --root."
            )
        return ds
    return LeRobotDataset.create(
        repo_id=repo_id,
        fps=cfg.fps,
        features=features,
        root=root,
        robot_type=cfg.family,
        use_videos=use_videos,
        rgb_encoder=encoder,
    )


def next_seed(root: Path) -> int:
    """One past the largest ``episode_seed`` already in the dataset's parquet files (0 if none)."""
    import pyarrow.parquet as pq

    best = -1
    for f in sorted((root / "data").rglob("*.parquet")):
        col = pq.read_table(f, columns=["episode_seed"]).column("episode_seed").to_pylist()
        best = max([best] + [int(v[0] if isinstance(v, list) else v) for v in col])
    return best + 1


@contextmanager
def sigint_deferred():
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


def drop_partial_episode(ds) -> None:
    """Discard the frames of an episode that was not saved (after Ctrl-C)."""
    try:
        pending = ds.has_pending_frames()
    except KeyError:  # a buffer left half-reset
        pending = True
    if pending:
        ds.clear_episode_buffer()

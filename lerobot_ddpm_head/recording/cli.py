"""``ddpm-head-record``: roll out a scripted expert and write a LeRobotDataset v3.

ddpm-head-record --task PointMaze_Ring-v3 --episodes 100 --root data/ring --repo-id me/ring
ddpm-head-record --task FetchPush-v4 --episodes 200 --camera --only-success --action-noise 0.05
ddpm-head-record --task FetchPush-v4 --episodes 200 --obs-type pixels_agent_pos --cameras front,side \
    --video-codec lossless
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

DEFAULT_VIDEO = True  # camera frames as AV1 video by default (measured in docs/envs_and_recording.md)


def build_parser() -> argparse.ArgumentParser:
    from lerobot_ddpm_head.experts import (
        expert_tasks,  # the registry: numpy-only, no mujoco
    )

    tasks = ", ".join(expert_tasks())
    p = argparse.ArgumentParser(
        prog="ddpm-head-record",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"Tasks with an expert: {tasks}.",
    )
    # Not argparse choices: a task without an expert gets the registry's one-line error naming the data route.
    p.add_argument("--task", required=True, metavar="TASK", help=f"env task with a scripted expert: {tasks}")
    p.add_argument("--expert", default="auto", help="expert name (default: the task's expert)")
    p.add_argument("--episodes", type=int, default=50, help="episodes to save (default 50)")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="first reset seed; episode i uses seed+i (default 0, or continue after --append)",
    )
    p.add_argument("--only-success", action="store_true", help="keep only successful episodes")
    p.add_argument("--max-attempts", type=int, default=None, help="rollouts at most (default 4x episodes)")
    p.add_argument("--action-noise", type=float, default=0.0, help="std of Gaussian noise on expert actions")
    p.add_argument(
        "--record-clean-actions",
        action="store_true",
        help="with --action-noise: execute the noisy action but record the expert's clean one (DART-style recovery demonstrations)",
    )
    p.add_argument("--root", default=None, help="dataset folder (default $HF_LEROBOT_HOME/<repo-id>)")
    p.add_argument("--repo-id", default=None, help="dataset repo id (default local/<task>)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    g.add_argument("--append", action="store_true", help="add episodes to an existing dataset at --root")
    p.add_argument(
        "--obs-type",
        choices=("state", "pixels_state", "pixels_agent_pos"),
        default=None,
        help="what is recorded: state (default), pixels_state (= --camera: state + observation.image) or "
        "pixels_agent_pos (observation.images.<view> + proprioception only; Fetch and PointMaze)",
    )
    p.add_argument(
        "--cameras",
        default=None,
        help="pixels_agent_pos views, comma-separated, e.g. front,side (default: the task's views)",
    )
    p.add_argument("--camera", action="store_true", help="also record a headless camera (observation.image)")
    p.add_argument("--height", type=int, default=96, help="camera height (default 96)")
    p.add_argument("--width", type=int, default=96, help="camera width (default 96)")
    p.add_argument("--camera-name", default=None, help="MuJoCo camera name (default: the env's view)")
    p.add_argument(
        "--video",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="store camera frames as AV1 video (--video) or as PNG images in the parquet files (--no-video); "
        f"default: {'video' if DEFAULT_VIDEO else 'images'}",
    )
    p.add_argument("--images", action="store_true", help="the same as --no-video")
    p.add_argument(
        "--video-codec",
        choices=("av1", "lossless"),
        default=None,
        help="how video frames are compressed: av1 (LeRobot's default, SVT-AV1 CRF 30 4:2:0) or lossless "
        "(H.264 CRF 0 4:4:4: keeps few-pixel markers; 2x the files); default av1",
    )
    p.add_argument("--episode-length", type=int, default=None, help="steps per episode (default: the task's)")
    p.add_argument("--maze-map", default=None, help="PointMaze layout as JSON, e.g. '[[1,1,1],[1,0,1],...]'")
    p.add_argument("--start-cell", default=None, help="PointMaze start cell 'row,col'")
    p.add_argument("--goal-cell", default=None, help="PointMaze goal cell 'row,col'")
    p.add_argument("--push-to-hub", action="store_true", help="upload with LeRobotDataset.push_to_hub")
    p.add_argument("--private", action="store_true", help="create the Hub repo private")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _obs_type(args) -> str:
    if args.obs_type is None:
        return "pixels_state" if args.camera else "state"
    if args.camera and args.obs_type != "pixels_state":
        raise SystemExit(f"error: --camera means --obs-type pixels_state, not {args.obs_type}: pass one of them.")
    return args.obs_type


def _use_videos(args) -> bool:
    if args.images and args.video:
        raise SystemExit("error: --images and --video exclude each other: pass one of them.")
    use_videos = False if args.images else (DEFAULT_VIDEO if args.video is None else args.video)
    if args.video_codec is not None and not use_videos:
        raise SystemExit(
            f"error: --video-codec {args.video_codec} compresses videos, but frames are stored as PNG images "
            "here: drop --images/--no-video or --video-codec."
        )
    return use_videos


def _cell(text: str | None, name: str):
    if text is None:
        return None
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"error: --{name}={text!r} is not a cell: write it as row,col (e.g. 1,2).") from None
    return [r, c]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.record_clean_actions and args.action_noise <= 0:
        raise SystemExit(
            "error: --record-clean-actions records the expert's action where --action-noise led the robot; "
            "add --action-noise (e.g. 0.3)."
        )
    cfg_kwargs = {
        "obs_type": _obs_type(args),
        "observation_height": args.height,
        "observation_width": args.width,
        "camera_name": args.camera_name,
        "cameras": [c.strip() for c in args.cameras.split(",") if c.strip()] if args.cameras is not None else None,
        "episode_length": args.episode_length,
    }
    if args.maze_map or args.start_cell or args.goal_cell:
        from lerobot_ddpm_head.envs.families import family_of_task

        fam = family_of_task(args.task)
        if fam is None or "maze_map" not in fam.env_kwargs:
            raise SystemExit(
                f"error: --maze-map/--start-cell/--goal-cell only apply to PointMaze tasks, not {args.task}."
            )
        try:
            cfg_kwargs["maze_map"] = json.loads(args.maze_map) if args.maze_map else None
        except json.JSONDecodeError as e:
            raise SystemExit(
                f"error: --maze-map is not JSON ({e}): write it like '[[1,1,1],[1,0,1],[1,1,1]]'."
            ) from None
        cfg_kwargs["start_cell"] = _cell(args.start_cell, "start-cell")
        cfg_kwargs["goal_cell"] = _cell(args.goal_cell, "goal-cell")
    from lerobot_ddpm_head.recording.recorder import (
        DatasetExistsError,
        RecordingSummary,
        record_dataset,
    )

    summary = RecordingSummary()
    try:
        ds = record_dataset(
            args.task,
            args.expert,
            args.episodes,
            args.root,
            args.repo_id,
            seed=args.seed,
            only_success=args.only_success,
            action_noise=args.action_noise,
            record_noisy_actions=not args.record_clean_actions,
            overwrite=args.overwrite,
            append=args.append,
            max_attempts=args.max_attempts,
            use_videos=_use_videos(args),
            video_codec=args.video_codec or "av1",
            push_to_hub=args.push_to_hub,
            private=args.private,
            progress=not args.no_progress,
            summary=summary,
            **cfg_kwargs,
        )
    except KeyboardInterrupt:
        print(f"interrupted: {summary.line()}", file=sys.stderr)
        return 130
    except (ValueError, DatasetExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{summary.line()} -> {ds.root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

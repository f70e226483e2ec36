"""Build our wrapped gymnasium-robotics envs. This is the gym entry point of every ``ddpm_head/<task>`` id.

Heavy imports (mujoco, gymnasium_robotics) happen here, inside the function, never at package import.
"""

from __future__ import annotations

import os

from lerobot_ddpm_head.envs import specs
from lerobot_ddpm_head.envs.wrappers import LeRobotObservationWrapper, find_renderer

# A free camera that frames the Fetch table (the upstream default makes the block a few pixels at 96 px).
FETCH_CAMERA = {"lookat": [1.3, 0.75, 0.45], "distance": 1.1, "azimuth": 180.0, "elevation": -40.0}

DESCRIPTIONS = {
    "FetchReach-v4": "Move the gripper to the red target.",
    "FetchPush-v4": "Push the block to the red target.",
    "FetchPickAndPlace-v4": "Pick up the block and place it at the red target.",
    "FetchSlide-v4": "Slide the puck to the red target.",
    "PointMaze_Ring-v3": "Drive the ball around the pillar to the goal.",
}


def _ensure_gl_backend() -> None:
    # MuJoCo picks its GL backend at import time: headless EGL unless the user chose one.
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def _fast_render_settings(env) -> None:
    """Shadows and multisampling off: a 96x96 frame costs a few ms on one CPU core instead of ~20."""
    base = env.unwrapped
    for holder in (base, getattr(base, "point_env", None), getattr(base, "robot_env", None)):
        model = getattr(holder, "model", None)
        if model is not None:
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0


def _set_camera(env, camera_name: str | None, default_cam: dict | None) -> None:
    import mujoco

    renderer = find_renderer(env)
    if camera_name is not None:
        cam_id = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            names = [mujoco.mj_id2name(renderer.model, mujoco.mjtObj.mjOBJ_CAMERA, i)
                     for i in range(renderer.model.ncam)]
            raise ValueError(f"camera_name={camera_name!r} is not a camera of this model: use one of {names} "
                             f"or leave it unset for the default view.")
        renderer.camera_id = cam_id
    elif default_cam is not None:
        renderer.default_cam_config = dict(default_cam)


def make_robotics_env(family: str, task: str, obs_type: str = "state", width: int = 96, height: int = 96,
                      camera_name: str | None = None, episode_length: int | None = None,
                      maze_map=None, start_cell=None, goal_cell=None, tasks_to_complete=None,
                      **unused):
    """Upstream env -> fast render settings -> :class:`LeRobotObservationWrapper`.

    gym.make adds the TimeLimit (``max_episode_steps``) outside this wrapper.
    """
    if unused:
        raise TypeError(f"unexpected env kwargs {sorted(unused)} for {family}/{task}.")
    _ensure_gl_backend()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    camera = obs_type == "pixels_state"
    common = {"render_mode": "rgb_array", "width": width, "height": height,
              "max_episode_steps": episode_length, "disable_env_checker": True}
    reset_options, option_keys, default_cam = {}, (), None
    terminate = False
    if family == "fetch":
        spec = specs.fetch_spec(task, episode_length)
        env = gym.make(spec.gym_id, **common)
        success_fn = lambda raw, info: float(info.get("is_success", 0.0)) > 0.5  # noqa: E731
        default_cam = FETCH_CAMERA
    elif family == "pointmaze":
        import numpy as np

        from lerobot_ddpm_head.envs.mazes import resolve_layout

        spec = specs.pointmaze_spec(task, episode_length)
        layout = resolve_layout(task, maze_map, start_cell, goal_cell)
        env = gym.make(spec.gym_id, maze_map=[list(r) for r in layout.maze_map], continuing_task=False,
                       reset_target=False, **common)
        # Every maze gym.make leaves ant_maze<time>.xml in the temp folder; the model is loaded already.
        tmp_xml = getattr(env.unwrapped, "tmp_xml_file_path", None)
        if tmp_xml and os.path.exists(tmp_xml):
            os.remove(tmp_xml)
        if layout.start_cell is not None:
            reset_options["reset_cell"] = np.array(layout.start_cell)
        if layout.goal_cell is not None:
            reset_options["goal_cell"] = np.array(layout.goal_cell)
        option_keys = ("reset_cell", "goal_cell")
        success_fn = lambda raw, info: bool(info.get("success", False))  # noqa: E731
        terminate = True  # continuing_task=False already terminates; keep is_success and termination together
    elif family == "adroit":
        spec = specs.adroit_spec(task, episode_length)
        env = gym.make(spec.gym_id, **common)
        success_fn = lambda raw, info: bool(info.get("success", False))  # noqa: E731
    elif family == "kitchen":
        spec = specs.kitchen_spec(task, episode_length)
        wanted = list(tasks_to_complete or ["microwave", "kettle", "light switch", "slide cabinet"])
        env = gym.make(spec.gym_id, tasks_to_complete=wanted, **common)
        success_fn = lambda raw, info: set(wanted) <= set(info.get("episode_task_completions", ()))  # noqa: E731
    else:
        raise ValueError(f"Unknown env family {family!r}: use fetch, pointmaze, adroit or kitchen.")
    _fast_render_settings(env)
    _set_camera(env, camera_name, default_cam)
    return LeRobotObservationWrapper(env, spec, success_fn, camera=camera, reset_options=reset_options,
                                     terminate_on_success=terminate, upstream_option_keys=option_keys,
                                     task_description=DESCRIPTIONS.get(task, task))

"""Build our wrapped gymnasium-robotics envs. This is the gym entry point of every ``ddpm_head/<task>`` id.

What differs between families comes from their record in :mod:`lerobot_ddpm_head.envs.families`: the
spec, the upstream builder below (``EnvFamily.build``), the success rule, the camera and the reset options.
Heavy imports (mujoco, gymnasium_robotics) happen here, inside the functions, never at package import.
"""

from __future__ import annotations

import os

from lerobot_ddpm_head.envs.families import CameraView, get_family
from lerobot_ddpm_head.envs.specs import TaskSpec
from lerobot_ddpm_head.envs.wrappers import LeRobotObservationWrapper, find_renderer


def _ensure_gl_backend() -> None:
    # MuJoCo picks its GL backend at import time: headless EGL unless the user chose one.
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def _sim_holder(env):
    """The object that owns the simulated ``model``/``data`` (PointMaze keeps them on ``point_env``)."""
    base = env.unwrapped
    return next(h for h in (getattr(base, "point_env", None), getattr(base, "robot_env", None), base) if h is not None)


def make_views(env, views: dict[str, CameraView], height: int, width: int):
    """A MultiViewRenderer on the env's simulation. Fetch moves its goal site in ``_render_callback``
    (upstream calls it before every render), so it is called before each set of frames here too."""
    from lerobot_ddpm_head.envs.cameras import MultiViewRenderer

    holder = _sim_holder(env)
    return MultiViewRenderer(
        holder.model, holder.data, views, height, width, getattr(env.unwrapped, "_render_callback", None)
    )


def _fast_render_settings(env) -> None:
    """Shadows and multisampling off: a 96x96 frame costs a few ms on one CPU core instead of ~20."""
    base = env.unwrapped
    for holder in (base, getattr(base, "point_env", None), getattr(base, "robot_env", None)):
        model = getattr(holder, "model", None)
        if model is not None:
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0


def _set_camera(env, view: CameraView) -> None:
    import mujoco

    renderer = find_renderer(env)
    if view.mujoco_camera is not None:
        cam_id = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_CAMERA, view.mujoco_camera)
        if cam_id < 0:
            names = [
                mujoco.mj_id2name(renderer.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(renderer.model.ncam)
            ]
            raise ValueError(
                f"camera_name={view.mujoco_camera!r} is not a camera of this model: use one of "
                f"{names} or leave it unset for the default view."
            )
        renderer.camera_id = cam_id
    elif view.free is not None:
        renderer.default_cam_config = dict(view.free)


# ---------------------------------------------------------------- upstream builders (EnvFamily.build)
# (spec, make_kwargs, **env_kwargs) -> (upstream env, reset options merged into every reset)
def make_upstream(spec: TaskSpec, make_kwargs: dict):
    """Fetch, Adroit: the upstream id as it is."""
    import gymnasium as gym

    return gym.make(spec.gym_id, **make_kwargs), {}


def make_pointmaze(spec: TaskSpec, make_kwargs: dict, maze_map=None, start_cell=None, goal_cell=None):
    """The layout's maze map, ``continuing_task=False``; fixed start/goal cells become reset options."""
    import gymnasium as gym
    import numpy as np

    from lerobot_ddpm_head.envs.mazes import resolve_layout

    layout = resolve_layout(spec.task, maze_map, start_cell, goal_cell)
    env = gym.make(
        spec.gym_id,
        maze_map=[list(r) for r in layout.maze_map],
        continuing_task=False,
        reset_target=False,
        **make_kwargs,
    )
    # Every maze gym.make leaves ant_maze<time>.xml in the temp folder; the model is loaded already.
    tmp_xml = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if tmp_xml and os.path.exists(tmp_xml):
        os.remove(tmp_xml)
    reset_options = {}
    if layout.start_cell is not None:
        reset_options["reset_cell"] = np.array(layout.start_cell)
    if layout.goal_cell is not None:
        reset_options["goal_cell"] = np.array(layout.goal_cell)
    return env, reset_options


def make_kitchen(spec: TaskSpec, make_kwargs: dict, tasks_to_complete=()):
    import gymnasium as gym

    return gym.make(spec.gym_id, tasks_to_complete=list(tasks_to_complete), **make_kwargs), {}


def make_robotics_env(
    family: str,
    task: str,
    obs_type: str = "state",
    width: int = 96,
    height: int = 96,
    camera_name: str | None = None,
    cameras: list[str] | None = None,
    episode_length: int | None = None,
    **env_kwargs,
):
    """Upstream env (the family's builder) -> fast render settings -> :class:`LeRobotObservationWrapper`.

    ``obs_type="pixels_agent_pos"`` renders ``cameras`` (view names of the family; None: the task's default
    views) with one reused ``mujoco.Renderer`` each. ``env_kwargs`` are the family's own (``EnvFamily.env_kwargs``: PointMaze's layout, Kitchen's tasks);
    gym.make adds the TimeLimit (``max_episode_steps``) outside this wrapper.
    """
    fam = get_family(family)
    unused = {k: v for k, v in env_kwargs.items() if k not in fam.env_kwargs and v is not None}
    if unused:
        raise TypeError(f"unexpected env kwargs {sorted(unused)} for {family}/{task}.")
    spec = fam.spec(task, episode_length)
    kwargs = fam.resolve_env_kwargs(env_kwargs)
    _ensure_gl_backend()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    make_kwargs = {
        "render_mode": "rgb_array",
        "width": width,
        "height": height,
        "max_episode_steps": episode_length,
        "disable_env_checker": True,
    }
    env, reset_options = fam.builder(spec, make_kwargs, **kwargs)
    _fast_render_settings(env)
    _set_camera(env, CameraView(mujoco_camera=camera_name) if camera_name is not None else fam.default_view)
    views = None
    if obs_type == "pixels_agent_pos":
        names = list(fam.default_cameras(task) if cameras is None else cameras)
        fam.check_cameras(names)
        views = make_views(env, {n: fam.cameras[n] for n in names}, height, width)
    return LeRobotObservationWrapper(
        env,
        spec,
        lambda raw, info: fam.success(raw, info, kwargs),
        camera=obs_type == "pixels_state",
        views=views,
        reset_options=reset_options,
        terminate_on_success=fam.terminates_on_success,
        upstream_option_keys=fam.reset_option_keys,
        task_description=fam.description(task),
    )

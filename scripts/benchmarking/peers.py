"""The policies compared, as the `lerobot-train` flags that make each one, and the tasks they run on.

Every peer trains from the task's ready config (`configs/<task>.json`: dataset, env, batch size, seed
policy) with these flags on top, so data, batch size, step budget and evaluation are the same for all.
The number of actions executed per chunk (`n_action_steps`) is the task config's for every peer, so the
peers re-plan at the same rate; `horizon`/`chunk_size` is 16 and `n_obs_steps` 2 (ACT: 1, all it takes)
for all.
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# The benchmark's tasks: four of the ready configs (ring first: it is also the two-route test).
TASKS = ["PointMaze_Ring-v3", "FetchPush-v4", "FetchPickAndPlace-v4", "PointMaze_Medium-v3"]
# The ready configs that see the task only through cameras (configs/<task>-pixels.json); the image peers
# train with their ResNet-18 trunks (random init: nothing is downloaded) on the same views.
PIXEL_TASKS = ["PointMaze_Ring-v3-pixels", "PointMaze_Medium-v3-pixels"]

_UNET = ["--policy.down_dims=[64,128,256]"]
_ACT_SMALL = ["--policy.dim_model=128", "--policy.n_heads=4", "--policy.dim_feedforward=512"]

PEERS: dict[str, list[str]] = {
    # ddpm_head as its config ships it (an MLP denoiser, x0-prediction, DDIM-10).
    "ddpm_head": [],
    # on a camera task: ddpm_head with LeRobot diffusion's image trunk (ResNet-18, random init)
    "ddpm_head_resnet18": ["--policy.vision_backbone=resnet18"],
    # ddpm_head with the same 1-D U-Net size, horizon and sampler steps as `diffusion` below.
    "ddpm_head_unet": ["--policy.denoiser_type=unet", *_UNET],
    # MLP against U-Net at one noise draw per sample and step (K = 1, as LeRobot diffusion trains): the
    # U-Net at the default K = 4 costs ~70 min of one core on Push, at K = 1 a quarter of that
    "ddpm_head_k1": ["--policy.noise_samples_per_item=1"],
    "ddpm_head_unet_k1": ["--policy.denoiser_type=unet", *_UNET, "--policy.noise_samples_per_item=1"],
    # LeRobot's diffusion at our size (its default U-Net, (512,1024,2048), is 250 M parameters: ~seconds
    # a chunk here, see benchmark_latency.py, and out of any CPU training budget); its other defaults
    # (epsilon-prediction, squaredcos schedule, 100 training timesteps), sampled with DDIM-10 like ours.
    "diffusion": [
        "--policy.type=diffusion", *_UNET, "--policy.horizon=16", "--policy.noise_scheduler_type=DDIM",
        "--policy.num_inference_steps=10", "--policy.pretrained_backbone_weights=null",
        "--policy.drop_n_last_frames=7",
    ],
    # the same with x0-prediction, ddpm_head's default: is a gap to ddpm_head the target or the network?
    "diffusion_x0": [
        "--policy.type=diffusion", *_UNET, "--policy.horizon=16", "--policy.noise_scheduler_type=DDIM",
        "--policy.num_inference_steps=10", "--policy.pretrained_backbone_weights=null",
        "--policy.drop_n_last_frames=7", "--policy.prediction_type=sample",
    ],
    # LeRobot's ACT, the regression peer, with and without its VAE. Its default transformer (dim 512,
    # ~50 M parameters) takes ~2.5 s a training step on this CPU; this is the same model at dim 128.
    "act": ["--policy.type=act", "--policy.chunk_size=16", *_ACT_SMALL, "--policy.pretrained_backbone_weights=null"],
    "act_no_vae": [
        "--policy.type=act", "--policy.chunk_size=16", *_ACT_SMALL, "--policy.use_vae=false",
        "--policy.pretrained_backbone_weights=null",
    ],
    # ACT's preset learning rate (1e-5, tuned for ~100 k steps) at ten times its value: does the regression
    # peer lose on these short budgets only because of its schedule?
    "act_no_vae_lr1e-4": [
        "--policy.type=act", "--policy.chunk_size=16", *_ACT_SMALL, "--policy.use_vae=false",
        "--policy.pretrained_backbone_weights=null", "--policy.optimizer_lr=1e-4", "--policy.optimizer_lr_backbone=1e-4",
    ],
}  # fmt: skip


def task_config(task: str) -> Path:
    path = ROOT / "configs" / f"{task}.json"
    if not path.is_file():
        raise SystemExit(f"no ready config for {task!r}: {path} is missing (one of {TASKS}?)")
    return path


def env_spec(task: str) -> tuple[str, dict]:
    """(gymnasium task, env config fields beyond type and task) of a ready config: what the policy observes."""
    env = json.loads(task_config(task).read_text())["env"]
    return env["task"], {k: v for k, v in env.items() if k not in ("type", "task")}


def image_flags(peer: str, task: str) -> list[str]:
    """A LeRobot peer's image path on a camera task: its ResNet-18 trunk (the config's `vision_backbone`,
    fast_cnn, is ddpm_head's) and, for `diffusion`, a crop the size of the view. Its default random crop
    (84x84 of 96x96) shifts the image against the robot's own position in `observation.state`, as
    ddpm_head's random shift does (which costs Medium from pixels 96 -> 62 %); so neither policy shifts."""
    _, fields = env_spec(task)
    policy_type = next((f.split("=")[1] for f in PEERS[peer] if f.startswith("--policy.type=")), "ddpm_head")
    if fields.get("obs_type", "state") == "state" or policy_type == "ddpm_head":
        return []
    out = ["--policy.vision_backbone=resnet18"]
    if policy_type == "diffusion":
        h, w = fields.get("observation_height", 96), fields.get("observation_width", 96)
        out.append(f"--policy.crop_shape=[{h},{w}]")
    return out


def flags(peer: str, task: str, steps: int, seed: int) -> list[str]:
    """The lerobot-train flags of one run: the peer's, the task's n_action_steps, budget and seed."""
    cfg = json.loads(task_config(task).read_text())
    n_action_steps = cfg["policy"].get("n_action_steps", 8)
    data = ROOT / cfg["dataset"]["root"]
    common = [f"--dataset.root={data}", f"--steps={steps}", f"--save_freq={steps}", f"--seed={seed}"]
    if peer not in PEERS:
        raise SystemExit(f"unknown policy {peer!r}; choose from {list(PEERS)}")
    return [*PEERS[peer], *image_flags(peer, task), f"--policy.n_action_steps={n_action_steps}", *common]

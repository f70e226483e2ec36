"""The real `lerobot-train` CLI: bad fields fail in one line, a killed run resumes exactly, DDP on CPU (gloo).

Every run here is a subprocess on the tiny toy dataset, a few steps long (the suite budget is CI's 2 cores).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from safetensors.torch import load_file

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "disabled"}


def train_args(repo_id, root, out, steps, *extra):
    return [
        "--policy.type=ddpm_head", f"--dataset.repo_id={repo_id}", f"--dataset.root={root}",
        f"--steps={steps}", "--batch_size=8", "--save_freq=4", "--log_freq=4", "--num_workers=0", "--seed=7",
        "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.mlp_hidden_dim=32",
        "--policy.scheduler_warmup_steps=2", f"--output_dir={out}", *extra,
    ]  # fmt: skip


def run(cmd, timeout=300):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ENV)


BAD_CLI_FIELDS = [
    ("--policy.horizon=0", "`horizon`=0 must be a positive integer."),
    (
        "--policy.noise_scheduler_type=ddim",
        "`noise_scheduler_type`='ddim' is not supported; use one of ['DDPM', 'DDIM']",
    ),
    ("--policy.guidance_scale=3", "`guidance_scale`=3.0 needs an unconditional model"),
]


@pytest.mark.parametrize("arg,message", BAD_CLI_FIELDS)
def test_bad_field_on_the_command_line_prints_our_line(toy_dataset, tmp_path, arg, message):
    """draccus replaces our ValueError by "Couldn't instantiate class DdpmHeadConfig"; our line comes just before it."""
    out = run([str(BIN / "lerobot-train"), *train_args(*toy_dataset, tmp_path / "o", 4, arg)], timeout=120)
    assert out.returncode == 1
    tail = out.stderr.strip().splitlines()[-3:]
    assert tail[0].endswith("ddpm_head config error: " + message) or message in tail[0], tail
    assert tail[-1].strip() == "PreTrainedConfig: Couldn't instantiate class DdpmHeadConfig using the given arguments."
    assert not (tmp_path / "o").exists()  # failed at parse time: no dataset loading, no output folder


def tensors(out, step="last"):
    return load_file(str(out / "checkpoints" / step / "pretrained_model" / "model.safetensors"))


def test_killed_run_resumes_to_the_same_weights_and_same_seed_is_deterministic(toy_dataset, tmp_path):
    steps = 12
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    # the uninterrupted run, and the same command killed (SIGKILL) once its first checkpoint is complete
    proc_ref = subprocess.Popen(
        [str(BIN / "lerobot-train"), *train_args(*toy_dataset, ref, steps)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    proc = subprocess.Popen(
        [str(BIN / "lerobot-train"), *train_args(*toy_dataset, cut, steps)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    last = cut / "checkpoints" / "last"
    deadline = time.time() + 240
    while not last.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc_ref.wait(timeout=300) == 0
    killed_at = int(os.readlink(last)) if last.is_symlink() else int(last.resolve().name)
    assert killed_at < steps, "the run finished before it could be killed; nothing was tested"

    # Determinism: same seed, same data -> the same weights at the same step (bit for bit).
    a, b = tensors(ref, f"{killed_at:06d}"), tensors(cut, f"{killed_at:06d}")
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)

    out = run(
        [
            str(BIN / "lerobot-train"),
            "--resume=true",
            f"--config_path={last / 'pretrained_model' / 'train_config.json'}",
        ]
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Resuming data order at epoch" in out.stderr
    a, b = tensors(ref), tensors(cut)
    assert int(b["ema_step"]) == steps
    assert any(k.startswith("ema_model.") for k in b)
    assert a.keys() == b.keys()
    # Bit-equal to the uninterrupted run, online and EMA weights alike. (This holds because the training noise
    # comes from the policy's checkpointed generator: LeRobot restores the global RNG on resume but a new
    # DataLoader iterator then draws its base seed from it, which shifted every later global draw.)
    diff = [k for k in a if not (a[k] == b[k]).all()]
    assert not diff, f"after lerobot-train --resume {len(diff)} of {len(a)} tensors differ from the uninterrupted run"


def test_ddp_on_cpu_with_two_processes(toy_dataset, tmp_path):
    """DDP through LeRobot's own engine: accelerate's Accelerator, launched with torchrun (gloo on CPU).

    (`accelerate launch --cpu --num_processes 2` starts ONE process with accelerate 1.16: its simple launcher
    only spreads CPU processes with --mpirun; under torchrun the Accelerator sees WORLD_SIZE=2 and picks
    MULTI_CPU with gloo. On GPUs the same script runs with `accelerate launch --multi_gpu --num_processes N`.)
    """
    out_dir = tmp_path / "ddp"
    cmd = [
        str(BIN / "torchrun"),
        "--nproc_per_node=2",
        "--master_port=0",
        "--rdzv_backend=c10d",
        "--rdzv_endpoint=localhost:0",
        str(BIN / "lerobot-train"),
        *train_args(*toy_dataset, out_dir, 4, "--policy.ema_decay=0.0"),
    ]
    out = run(cmd, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "x 2 = 16" in out.stdout + out.stderr  # effective batch size: two ranks of 8
    assert sorted(p.name for p in (out_dir / "checkpoints").iterdir()) == ["000004", "last"]  # saved once
    t = tensors(out_dir)
    assert int(t["ema_step"]) == 4  # one EMA update per optimiser step (not one per rank)
    # ema_decay=0: the EMA must equal the weights after the last all-reduced step, i.e. it tracked the same model.
    online = {k[len("model.") :]: v for k, v in t.items() if k.startswith("model.")}
    assert online and all((t["ema_model." + k] == v).all() for k, v in online.items())

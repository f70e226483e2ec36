"""Few-step distillation: a student of a trained ddpm_head samples both modes in one call, and is a normal checkpoint.

The two-mode toy (tests/test_multimodality.py's: one observation, chunks near +0.8 or -0.8) is distilled
through the policy's own forward/update; the ring maze through the real commands (record → lerobot-train →
ddpm-head-distill → lerobot-eval, --resume).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from helpers import HORIZON, MODE, make_config, save_tiny_act, two_mode_batch
from lerobot.configs.types import FeatureType, PolicyFeature
from safetensors.torch import load_file

from lerobot_ddpm_head.distill_cli import main as distill_main
from lerobot_ddpm_head.distill_cli import student_flags
from lerobot_ddpm_head.distillation import TeacherError
from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

BIN = Path(sys.executable).parent
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
TOY_FEATURES = dict(
    input_features={"observation.state": PolicyFeature(FeatureType.STATE, (2,))},
    output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
    n_obs_steps=1,
    horizon=HORIZON,
    n_action_steps=1,
)


def fit(policy: DdpmHeadPolicy, steps: int, lr: float, seed: int = 0) -> DdpmHeadPolicy:
    g = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=lr)
    policy.train()
    for _ in range(steps):
        loss, _ = policy.forward(two_mode_batch(128, g))
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
    return policy.eval()


def chunk_means(policy: DdpmHeadPolicy, steps: int, n: int = 400) -> torch.Tensor:
    policy.config.num_inference_steps = steps
    with torch.no_grad():
        model = policy.inference_model
        cond = model.encoder({"observation.state": torch.zeros(n, 1, 2)})
        return model.sample(cond, generator=torch.Generator().manual_seed(1)).mean(dim=(1, 2))


@pytest.fixture(scope="module")
def toy_teacher(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    teacher = fit(DdpmHeadPolicy(make_config(**TOY_FEATURES, ema_decay=0.99)), 1200, 2e-3)
    folder = tmp_path_factory.mktemp("toy_teacher")
    teacher.save_pretrained(folder)
    return folder


def toy_student(teacher: Path, **kw) -> DdpmHeadPolicy:
    kw = {"ema_decay": 0.99, "num_inference_steps": 1, **kw}
    return DdpmHeadPolicy(make_config(**TOY_FEATURES, distill_teacher_path=str(teacher), **kw))  # make_config's sizes


def shares(m: torch.Tensor) -> tuple[float, float, float]:
    return float((m < -0.4).float().mean()), float((m > 0.4).float().mean()), float((m.abs() < 0.4).float().mean())


def test_the_undistilled_teacher_averages_the_modes_in_one_step(toy_teacher):
    """What distillation must fix: the teacher's own DDIM-1 chunk is E[x_0 | x_T], near the mean of the modes."""
    teacher = DdpmHeadPolicy.from_pretrained(toy_teacher)
    _, _, between = shares(chunk_means(teacher, 1))
    assert between > 0.5, between
    left, right, between = shares(chunk_means(teacher, 10))
    assert between < 0.05 and 0.3 < left < 0.7, (left, right, between)


def test_the_student_starts_as_the_teacher_and_samples_both_modes_in_one_and_two_calls(toy_teacher):
    student = toy_student(toy_teacher)
    teacher = DdpmHeadPolicy.from_pretrained(toy_teacher)
    student.train().forward(two_mode_batch(8, torch.Generator().manual_seed(2)))  # the first loss loads the teacher
    for name, p in {**student.model.state_dict(), **student.ema_model.state_dict()}.items():
        assert torch.equal(p, teacher.ema_model.state_dict()[name]), name  # both start as the teacher's EMA weights
    fit(student, 300, 1e-3, seed=1)
    assert student.config.distill_train_steps == 300
    assert not any(k.startswith("_teacher") or "teacher" in k for k in student.state_dict())  # only the student
    for steps in (1, 2):
        m = chunk_means(student, steps)
        left, right, between = shares(m)
        assert 0.3 < left < 0.7 and 0.3 < right < 0.7, (steps, left, right)
        assert between < 0.05, (steps, between)
        assert abs(float(m[m > 0.4].mean()) - MODE) < 0.1  # each chunk at its mode, not smeared toward 0


def test_a_student_refuses_samplers_it_was_not_made_for(toy_teacher):
    for field, value in [
        ("num_inference_steps", 10),
        ("noise_scheduler_type", "DDPM"),
        ("eta", 0.5),
        ("timestep_spacing", "leading"),
        ("prediction_type", "epsilon"),
    ]:
        with pytest.raises(ValueError, match=rf"`{field}`=.*student distilled from") as e:
            toy_student(toy_teacher, **{field: value})
        assert "\n" not in str(e.value)


def test_a_student_with_another_network_than_the_teacher_is_refused(toy_teacher):
    with pytest.raises(TeacherError, match=r"mlp_hidden_dim=128 \(teacher: 64\).*ddpm-head-distill") as e:
        toy_student(toy_teacher, mlp_hidden_dim=128)
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------- the commands, on the ring maze


def sh(*cmd: str, timeout: int = 600) -> subprocess.CompletedProcess:
    out = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, env=ENV)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-4000:])
    return out


@pytest.fixture(scope="module")
def ring_teacher(tmp_path_factory) -> Path:
    """A (barely) trained ring teacher, through ddpm-head-record and lerobot-train."""
    tmp = tmp_path_factory.mktemp("ring_teacher")
    data = tmp / "ring"
    sh(str(BIN / "ddpm-head-record"), "--task", "PointMaze_Ring-v3", "--episodes", "3", "--root", str(data),
       "--repo-id", "local/ring", "--no-progress")  # fmt: skip
    sh(
        str(BIN / "lerobot-train"),
        "--policy.type=ddpm_head", "--env.type=pointmaze", "--env.task=PointMaze_Ring-v3",
        "--dataset.repo_id=local/ring", f"--dataset.root={data}", "--steps=4", "--batch_size=8",
        "--save_freq=4", "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--policy.mlp_hidden_dim=32", "--policy.mlp_num_blocks=1", "--policy.diffusion_step_embed_dim=16",
        "--policy.noise_samples_per_item=1", "--env_eval_freq=1000000", f"--output_dir={tmp / 'train'}",
        "--policy.distill_teacher_steps=7",  # a teacher's saved config holds every field: the student must not inherit it
    )  # fmt: skip
    return tmp / "train" / "checkpoints" / "last" / "pretrained_model"


def distil(teacher: Path, out: Path, steps: int, *extra: str) -> subprocess.CompletedProcess:
    return sh(str(BIN / "ddpm-head-distill"), f"--teacher={teacher}", f"--steps={steps}", f"--output_dir={out}",
              "--num_workers=0", "--batch_size=8", *extra)  # fmt: skip


def test_distil_eval_reload_and_resume_through_the_commands(ring_teacher, tmp_path):
    out = tmp_path / "student"
    run = distil(ring_teacher, out, 6, "--save_freq=3")
    assert "lerobot-train --config_path=" in run.stdout  # the equivalent lerobot-train command is printed
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["distill_teacher_path"] == str(ring_teacher.resolve())
    assert cfg["distill_train_steps"] == 6 and cfg["num_inference_steps"] == 1 and cfg["prediction_type"] == "sample"
    assert cfg["distill_teacher_steps"] == 5  # the default, not whatever the teacher's saved config held
    assert not any("teacher" in k for k in load_file(str(ckpt / "model.safetensors")))

    # lerobot-eval loads the student like any checkpoint, at one and at two steps; ten steps are refused
    for steps in (1, 2):
        ev = tmp_path / f"eval{steps}"
        sh(str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=pointmaze", "--env.task=PointMaze_Ring-v3",
           "--eval.n_episodes=1", "--eval.batch_size=1", f"--policy.num_inference_steps={steps}",
           f"--output_dir={ev}", "--policy.device=cpu")  # fmt: skip
        assert json.loads((ev / "eval_info.json").read_text())["overall"]["n_episodes"] == 1
    bad = subprocess.run(
        [str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=pointmaze", "--env.task=PointMaze_Ring-v3",
         "--eval.n_episodes=1", "--policy.num_inference_steps=10", f"--output_dir={tmp_path / 'bad'}"],
        capture_output=True, text=True, env=ENV, timeout=300,
    )  # fmt: skip
    assert bad.returncode != 0 and "`num_inference_steps`=10: this policy is a student" in bad.stderr

    # save/load: the same actions from the same noise; a trained student needs no teacher to load and act
    student = DdpmHeadPolicy.from_pretrained(ckpt)
    moved = tmp_path / "elsewhere"
    shutil.copytree(ckpt, moved)
    (moved / "config.json").write_text(json.dumps({**cfg, "distill_teacher_path": "/machine/that/trained/it"}))
    assert DdpmHeadPolicy.from_pretrained(moved).predict_action_chunk(
        {"observation.state": torch.zeros(1, 2, 4), "observation.environment_state": torch.zeros(1, 2, 2)}
    ).shape == (1, student.config.n_action_steps, 2)
    student.save_pretrained(tmp_path / "copy")
    again = DdpmHeadPolicy.from_pretrained(tmp_path / "copy")
    obs = {"observation.state": torch.randn(3, 2, 4), "observation.environment_state": torch.randn(3, 2, 2)}
    noise = torch.randn(3, student.config.horizon, 2)
    assert torch.equal(student.predict_action_chunk(obs, noise=noise), again.predict_action_chunk(obs, noise=noise))
    card = str(student.generate_model_card("local/ring", "ddpm_head", "apache-2.0", None))
    assert f"a 1-step student of `{ring_teacher.resolve()}`" in card and "6 distillation steps" in card

    # an interrupted distillation (only its step-3 checkpoint left) resumes to the same student, bit for bit
    ref = load_file(str(ckpt / "model.safetensors"))
    shutil.rmtree(out / "checkpoints" / "000006")
    (out / "checkpoints" / "last").unlink()
    (out / "checkpoints" / "last").symlink_to("000003")
    sh(str(BIN / "lerobot-train"), "--resume=true",
       f"--config_path={out / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}")  # fmt: skip
    resumed = load_file(str(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    diff = [k for k in ref if not torch.equal(ref[k], resumed[k])]
    assert not diff, f"{len(diff)} of {len(ref)} tensors differ after --resume"


def test_bad_teachers_and_steps_are_refused_in_one_line(ring_teacher, tmp_path, capsys):
    act = save_tiny_act(ring_teacher.parents[3] / "ring", "local/ring", tmp_path / "act", chunk_size=16)
    no_ema = tmp_path / "no_ema"
    shutil.copytree(ring_teacher, no_ema)
    cfg = json.loads((no_ema / "config.json").read_text())
    (no_ema / "config.json").write_text(json.dumps({**cfg, "use_ema": False}))
    cases = [
        (["--teacher", str(tmp_path / "nowhere")], "is not a checkpoint folder"),
        (["--teacher", str(act)], "is a 'act' checkpoint; distillation needs a ddpm_head teacher"),
        (["--teacher", str(no_ema)], "use_ema=false"),
        (["--teacher", str(ring_teacher), "--steps", "0"], "--steps=0 must be a positive number"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as e:
            distill_main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, err
    with pytest.raises(TeacherError, match="positive number"):
        student_flags(ring_teacher, -3)

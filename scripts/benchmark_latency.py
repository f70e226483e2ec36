"""Latency of one action chunk: ddpm_head against LeRobot's `diffusion`, side by side in one process.

Every row samples one chunk (batch 1) from the same observation with `predict_action_chunk`, timed as the
median of --calls calls after --warmup calls; the peers run one after the other, in one process, with the
same torch thread count. A second table splits a chunk into its denoiser calls:
ratio = chunk latency / (steps × one denoiser call), which is 1 when the sampler adds nothing.

    python scripts/benchmark_latency.py                 # writes benchmarks/latency.json and .png
    python scripts/benchmark_latency.py --quick         # fewer calls, skips LeRobot's 250M-parameter default
    python scripts/benchmark_latency.py --sampler-only  # only the sampler table below; writes nothing
    python scripts/benchmark_latency.py --images-only --out benchmarks/latency_images.json  # only the image rows

The sampler table (the default MLP head, DDIM-10, -2, -1) splits a chunk into its parts, each the median over
--rounds rounds, chunk and call measured back to back in each round so that a loaded machine shifts both:
chunk, one denoiser call, ratio = chunk / (steps × call), the once-a-chunk conditioning (observation encoder
and every step's FiLM, `denoiser.prepare`), and the sampler's own update per step (the DDIM loop with a
denoiser that returns a fixed tensor, so that only the step's tensor ops and the loop remain).

The observation/action sizes are the ring maze's (state 4, goal 2, action 2); no dataset is needed.

Image rows: the same chunk with one camera (`observation.images.front`, 3x96x96) beside the state, image
encoding included: ddpm_head with its fast CNN and with ResNet-18 (and with the FetchPush-v4-pixels config's
encoder on two 64x64 cameras), LeRobot diffusion's ResNet-18 path and LeRobot ACT with images (both with random weights: nothing is downloaded). A last table gives the image
encoders' training cost, one optimiser step of the whole policy (forward, backward, AdamW) on a batch of
64 samples x n_obs_steps 2 x n cameras, at 64x64 and 96x96, and the cost of encoding 2 frames at batch 1.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent


IMAGE_KEY = "observation.images.front"


def features(cameras: int = 0, size: int = 96):
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (2,)),
    }
    for k in range(cameras):
        inputs[IMAGE_KEY if k == 0 else f"observation.images.cam{k}"] = PolicyFeature(
            FeatureType.VISUAL, (3, size, size)
        )
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (2,))}


def make_ours(cameras: int = 0, size: int = 96, **kw):
    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig
    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

    inputs, outputs = features(cameras, size)
    return DdpmHeadPolicy(DdpmHeadConfig(device="cpu", input_features=inputs, output_features=outputs, **kw)).eval()


def make_lerobot_diffusion(cameras: int = 0, **kw):
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    inputs, outputs = features(cameras)
    cfg = DiffusionConfig(device="cpu", input_features=inputs, output_features=outputs, **kw)
    return DiffusionPolicy(cfg).eval()


def make_lerobot_act(cameras: int = 0, **kw):
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    inputs, outputs = features(cameras)
    return ACTPolicy(ACTConfig(device="cpu", input_features=inputs, output_features=outputs,
                               pretrained_backbone_weights=None, **kw)).eval()  # fmt: skip


def obs_batch(n_obs_steps: int, cameras: int = 0, size: int = 96) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    batch = {
        "observation.state": torch.randn(1, n_obs_steps, 4, generator=g),
        "observation.environment_state": torch.randn(1, n_obs_steps, 2, generator=g),
    }
    for key in list(features(cameras, size)[0])[2:]:
        batch[key] = torch.rand(1, n_obs_steps, 3, size, size, generator=g)
    return batch


def image_rows(calls: int, warmup: int) -> list[dict]:
    """One chunk (batch 1, DDIM-10 for the diffusion heads) from state + one 96x96 camera, encoding included;
    and ddpm_head as the FetchPush-v4-pixels config builds it (two 64x64 cameras)."""
    rows = []

    def add(name, policy, ms, encode_ms=None, note=""):
        model = getattr(policy, "model", None) or getattr(policy, "diffusion", None)
        row = {"policy": name, "chunk_ms": round(ms, 3), "image_encoding_ms": None if encode_ms is None else round(encode_ms, 3),
               "params": sum(q.numel() for q in model.parameters()), "note": note}  # fmt: skip
        rows.append(row)
        enc = f"   encoding 2 frames {encode_ms:6.2f} ms" if encode_ms is not None else ""
        print(f"{name:<58} chunk {ms:8.2f} ms{enc}   {row['params'] / 1e6:7.2f} M params", flush=True)

    batch = obs_batch(2, cameras=1)
    frames = batch[IMAGE_KEY][0]  # (2, 3, 96, 96): the 2 frames one chunk encodes
    for backbone in ("fast_cnn", "resnet18"):
        ours = make_ours(cameras=1, vision_backbone=backbone)
        encoder = ours.inference_model.encoder.rgb_encoders[0]
        with torch.inference_mode():
            enc_ms = median_ms(lambda e=encoder: e(frames), calls * 2, warmup)
        add(f"ddpm_head {backbone} + MLP, DDIM-10, 1 camera 96x96", ours, chunk_ms(ours, calls, warmup, batch), enc_ms)
    # configs/FetchPush-v4-pixels.json: two 64x64 views, a 16x16 keypoint map (one stride-2 convolution fewer)
    push = make_ours(cameras=2, size=64, vision_backbone="fast_cnn", fast_cnn_channels=(32, 32, 64), n_action_steps=1)
    push_batch = obs_batch(2, cameras=2, size=64)
    encoder = push.inference_model.encoder.rgb_encoders[0]
    with torch.inference_mode():
        enc_ms = median_ms(lambda: encoder(push_batch[IMAGE_KEY][0]), calls * 2, warmup)
    add("ddpm_head fast_cnn (32,32,64) + MLP, DDIM-10, 2 cameras 64x64", push,
        chunk_ms(push, calls, warmup, push_batch), enc_ms, "the FetchPush-v4-pixels config's encoder")  # fmt: skip
    same = dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(64, 128, 256), noise_scheduler_type="DDIM",
                num_inference_steps=10, pretrained_backbone_weights=None, use_group_norm=True)  # fmt: skip
    ours = make_ours(cameras=1, vision_backbone="fast_cnn", denoiser_type="unet", **same)
    add("ddpm_head fast_cnn + U-Net (64,128,256), DDIM-10", ours, chunk_ms(ours, calls, warmup, batch))
    theirs = make_lerobot_diffusion(cameras=1, **same)
    encoder = theirs.diffusion.rgb_encoder
    encoder = encoder[0] if isinstance(encoder, torch.nn.ModuleList) else encoder  # one encoder per camera
    with torch.inference_mode():
        enc_ms = median_ms(lambda: encoder(frames), calls * 2, warmup)
    add("lerobot diffusion resnet18 + U-Net (64,128,256), DDIM-10", theirs, chunk_ms(theirs, calls, warmup, batch), enc_ms,
        "LeRobot's image path, random weights")  # fmt: skip
    act = make_lerobot_act(cameras=1, chunk_size=16, n_action_steps=8, dim_model=128, n_heads=4, dim_feedforward=512)
    add("lerobot act resnet18 (dim 128, chunk 16), 1 frame", act, chunk_ms(act, calls, warmup, {k: v[:, -1] for k, v in batch.items()}),
        note="one forward pass per chunk; ACT sees the current frame only")  # fmt: skip
    return rows


def encoder_training_costs(reps: int) -> list[dict]:
    """One optimiser step of the whole policy (MLP head, noise_samples_per_item 4) on 64 samples x 2 frames x
    n cameras, no data loading; and encoding 2 frames (batch 1) in eval mode."""
    rows = []
    for backbone, size, cameras in (("fast_cnn", 64, 1), ("fast_cnn", 96, 1), ("fast_cnn", 64, 2), ("fast_cnn", 96, 2),
                                    ("resnet18", 64, 1), ("resnet18", 96, 1), ("resnet18", 96, 2)):  # fmt: skip
        policy = make_ours(cameras=cameras, size=size, vision_backbone=backbone).train()
        batch = {k: v.expand(64, *v.shape[1:]).clone() for k, v in obs_batch(2, cameras, size).items()}
        batch["action"] = torch.rand(64, 16, 2) * 2 - 1
        batch["action_is_pad"] = torch.zeros(64, 16, dtype=torch.bool)
        opt = torch.optim.AdamW(policy.model.parameters(), lr=1e-4)

        def step(p=policy, b=batch, o=opt):
            o.zero_grad()
            p.forward(b)[0].backward()
            o.step()

        train_s = median_ms(step, reps, 1) / 1e3
        encoder = policy.model.encoder.rgb_encoders[0].eval()
        frames = torch.rand(2, 3, size, size)
        with torch.inference_mode():
            enc_ms = median_ms(lambda e=encoder, f=frames: e(f), 50, 5)
        row = {"encoder": backbone, "size": size, "cameras": cameras, "train_step_s": round(train_s, 3),
               "encode_2_frames_ms": round(enc_ms, 3), "encoder_params": sum(q.numel() for q in encoder.parameters())}  # fmt: skip
        rows.append(row)
        print(f"  {backbone:<9} {size}x{size} x {cameras} camera(s): training step {train_s:6.3f} s (64 x 2 x {cameras} "
              f"images)   encode 2 frames {enc_ms:6.2f} ms   encoder {row['encoder_params'] / 1e6:.3f} M params", flush=True)  # fmt: skip
    return rows


def median_ms(fn, calls: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def chunk_ms(policy, calls, warmup, batch=None) -> float:
    batch = obs_batch(policy.config.n_obs_steps) if batch is None else batch
    policy.reset()

    @torch.inference_mode()
    def once():
        policy.predict_action_chunk(batch)

    return median_ms(once, calls, warmup)


def denoiser_call_ms(policy, calls, warmup) -> float:
    """One network evaluation at batch 1, as the sampler makes it."""
    cfg = policy.config
    x = torch.randn(1, cfg.horizon, 2)
    t = torch.tensor([10])
    if hasattr(policy, "inference_model"):  # ours: the trunk, with the conditioning precomputed per chunk
        from lerobot_ddpm_head.denoiser import prepare

        model = policy.inference_model
        cond = model.encoder(obs_batch(cfg.n_obs_steps))
        denoise = prepare(model.denoiser, cond, torch.tensor([10]))
        fn = lambda: denoise(x, t)  # noqa: E731
    else:
        unet = policy.diffusion.unet
        cond = torch.randn(1, (4 + 2) * cfg.n_obs_steps)
        fn = lambda: unet(x, t, global_cond=cond)  # noqa: E731
    with torch.inference_mode():
        return median_ms(fn, calls, warmup)


def conditioning_ms(policy, calls, warmup) -> float:
    """The once-per-chunk work before the first denoising step: observation encoder (+ ours: every step's FiLM)."""
    batch = obs_batch(policy.config.n_obs_steps)
    if hasattr(policy, "inference_model"):
        from lerobot_ddpm_head.denoiser import prepare

        model = policy.inference_model
        timesteps = model.inference_schedule().timesteps
        fn = lambda: prepare(model.denoiser, model.encoder(batch), timesteps)  # noqa: E731
    else:
        fn = lambda: policy.diffusion._prepare_global_conditioning(batch)  # noqa: E731
    with torch.inference_mode():
        return median_ms(fn, calls, warmup)


def sampler_rows(rounds: int, calls: int, warmup: int) -> list[dict]:
    """The default MLP head at DDIM-10, -2, -1: chunk, one call, their ratio, conditioning and the DDIM update."""
    from lerobot_ddpm_head.samplers import ddim_sample

    rows = []
    for steps in (10, 2, 1):
        policy = make_ours(num_inference_steps=steps)
        model = policy.inference_model
        schedule = model.inference_schedule()
        clip = policy.config.clip_sample_range if policy.config.clip_sample else None
        out, x_T = torch.randn(1, policy.config.horizon, 2), torch.randn(1, policy.config.horizon, 2)

        def update_only(s=schedule, m=model, c=clip, out=out, x_T=x_T):
            ddim_sample(lambda x, t: out, s, x_T, prediction_type=m.prediction_type, eta=0.0, clip_sample_range=c)

        parts = {"chunk": [], "call": [], "ratio": [], "cond": [], "update": []}
        for _ in range(rounds):
            ms = chunk_ms(policy, calls, warmup)
            call = denoiser_call_ms(policy, calls * 2, warmup)
            parts["chunk"].append(ms)
            parts["call"].append(call)
            parts["ratio"].append(ms / (steps * call))
            parts["cond"].append(conditioning_ms(policy, calls, warmup))
            with torch.inference_mode():
                parts["update"].append(median_ms(update_only, calls * 2, warmup) / steps)
        m = {k: statistics.median(v) for k, v in parts.items()}
        row = {"sampler": "DDIM", "steps": steps, "chunk_ms": round(m["chunk"], 3), "denoiser_call_ms": round(m["call"], 4),
               "chunk_over_steps_x_call": round(m["ratio"], 3), "conditioning_ms": round(m["cond"], 3),
               "sampler_update_per_step_ms": round(m["update"], 4), "rounds": rounds}  # fmt: skip
        rows.append(row)
        print(f"  ddpm_head default (MLP), DDIM-{steps:<2}  chunk {m['chunk']:6.3f} ms   call {m['call']:6.4f} ms   "
              f"ratio {m['ratio']:5.3f}   conditioning {m['cond']:6.3f} ms   DDIM update {m['update']:6.4f} ms/step", flush=True)  # fmt: skip
    return rows


def n_params(policy) -> int:
    model = policy.model if hasattr(policy, "model") else policy.diffusion
    return sum(p.numel() for p in model.parameters())


def _machine() -> dict:
    import lerobot

    return {
        "processor": platform.processor() or platform.machine(),
        "cpus": torch.get_num_threads(),
        "torch": torch.__version__,
        "lerobot": lerobot.__version__,
        "python": platform.python_version(),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=50)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="10 calls; skip LeRobot diffusion's default 250M U-Net")
    p.add_argument("--sampler-only", action="store_true", help="print the sampler table only, write nothing")
    p.add_argument("--rounds", type=int, default=5, help="rounds of the sampler table (medians over them)")
    p.add_argument("--images-only", action="store_true", help="only the image rows (one process), written to --out")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "latency.json")
    args = p.parse_args(argv)
    calls, warmup = (10, 2) if args.quick else (args.calls, args.warmup)
    torch.manual_seed(0)
    # sub-millisecond parts need more calls than a chunk of LeRobot's U-Net: 100 per round at least
    sampler_calls = max(calls, 100)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    if args.sampler_only:
        sampler_rows(args.rounds, sampler_calls, warmup)
        return 0
    if args.images_only:
        print("with images (state + camera frames, encoding included):")
        with_images = image_rows(calls, warmup)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"command": "python scripts/benchmark_latency.py --images-only", "machine": _machine(),
                                        "calls": calls, "with_images": with_images}, indent=2))  # fmt: skip
        print(f"saved {args.out}")
        return 0
    rows = []

    def add(name, policy, sampler, steps, note="", n_calls=calls):
        ms = chunk_ms(policy, n_calls, warmup)
        call = denoiser_call_ms(policy, n_calls * 2, warmup)
        cond = conditioning_ms(policy, n_calls, warmup)
        row = {"policy": name, "sampler": sampler, "steps": steps, "chunk_ms": round(ms, 3), "denoiser_call_ms": round(call, 4),
               "chunk_over_steps_x_call": round(ms / (steps * call), 3), "conditioning_ms": round(cond, 3),
               # chunk − conditioning − steps × call, over steps: the sampler loop plus the policy's own per-chunk
               # work (input checks, x_T) spread over the steps; the sampler table below isolates the update
               "sampler_overhead_per_step_ms": round((ms - cond - steps * call) / steps, 4),
               "params": n_params(policy), "note": note}  # fmt: skip
        rows.append(row)
        print(f"{name:<38} {sampler:<5} {steps:>4} steps  chunk {ms:9.2f} ms   call {call:7.3f} ms   "
              f"ratio {row['chunk_over_steps_x_call']:.2f}   conditioning {cond:.2f} ms   "
              f"overhead/step {row['sampler_overhead_per_step_ms']:.3f} ms   {row['params'] / 1e6:7.2f} M params", flush=True)  # fmt: skip

    same = dict(horizon=16, n_obs_steps=2, n_action_steps=8, down_dims=(64, 128, 256))
    add("ddpm_head default (MLP)", make_ours(), "DDIM", 10, "the shipped default")
    for sched, steps in (("DDIM", 10), ("DDPM", 100)):
        ours = make_ours(denoiser_type="unet", noise_scheduler_type=sched, num_inference_steps=steps, **same)
        theirs = make_lerobot_diffusion(noise_scheduler_type=sched, num_inference_steps=steps, **same)
        add("ddpm_head U-Net (64,128,256)", ours, sched, steps, "same size as the LeRobot row below")
        add("lerobot diffusion (64,128,256)", theirs, sched, steps, "same size, horizon, steps")
    if not args.quick:
        theirs = make_lerobot_diffusion(
            noise_scheduler_type="DDIM", num_inference_steps=10, horizon=16, n_action_steps=8
        )
        add("lerobot diffusion default (512,1024,2048)", theirs, "DDIM", 10, "its default U-Net", n_calls=5)
        del theirs

    # the regression peer: one forward pass per chunk, whatever its size
    regression = []
    for name, kw in (("lerobot act default (dim 512, chunk 100)", {}),
                     ("lerobot act small (dim 128, chunk 16), as benchmark.py trains it",
                      dict(chunk_size=16, n_action_steps=8, dim_model=128, n_heads=4, dim_feedforward=512))):  # fmt: skip
        act = make_lerobot_act(**kw)
        ms = chunk_ms(act, calls, warmup, {k: v[:, 0] for k, v in obs_batch(1).items()})  # ACT: no time axis
        regression.append(
            {"policy": name, "chunk_ms": round(ms, 3), "params": sum(q.numel() for q in act.parameters())}
        )
        print(f"{name:<60} chunk {ms:8.2f} ms   {regression[-1]['params'] / 1e6:7.2f} M params", flush=True)

    print("with images (state + camera frames, encoding included):")
    with_images = image_rows(calls, warmup)
    print("image encoders, training cost (whole policy step, no data loading) and inference cost:")
    encoder_costs = encoder_training_costs(2 if args.quick else 3)

    print("the sampler's share of a chunk (default MLP head):")
    sampler = sampler_rows(args.rounds, sampler_calls, warmup)

    # the sampler axis of the default head
    axis = []
    for sched, steps in (
        ("DDPM", 100),
        ("DDIM", 50),
        ("DDIM", 20),
        ("DDIM", 10),
        ("DDIM", 5),
        ("DDIM", 2),
        ("DDIM", 1),
    ):
        ms = chunk_ms(make_ours(noise_scheduler_type=sched, num_inference_steps=steps), calls, warmup)
        axis.append({"sampler": sched, "steps": steps, "chunk_ms": round(ms, 3)})
        print(f"  ddpm_head default, {sched}-{steps}: {ms:.2f} ms")

    pairs = {}
    for r in rows:
        if "(64,128,256)" in r["policy"]:
            pairs.setdefault((r["sampler"], r["steps"]), {})["ours" if "ddpm_head" in r["policy"] else "lerobot"] = r[
                "chunk_ms"
            ]
    ratios = {f"{s}-{n}": round(v["ours"] / v["lerobot"], 3) for (s, n), v in pairs.items() if len(v) == 2}
    print("latency ratio ddpm_head / lerobot diffusion at the same size:", ratios)

    result = {
        "command": "python scripts/benchmark_latency.py" + (" --quick" if args.quick else ""),
        "machine": _machine(),
        "calls": calls,
        "rows": rows,
        "regression_peers": regression,
        "with_images": with_images,
        "encoder_costs": encoder_costs,
        "sampler_axis": axis,
        "sampler_overhead": sampler,
        "ratio_same_size": ratios,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        labels = [f"{a['sampler']}-{a['steps']}" for a in axis]
        ax.bar(labels, [a["chunk_ms"] for a in axis])
        ax.axhline(30, color="r", ls="--", lw=1, label="30 ms control budget")
        ax.set(ylabel="ms per action chunk (median)", title="ddpm_head default: chunk latency vs sampler steps (CPU)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out.with_suffix(".png"), dpi=120)
    except ImportError:
        pass
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

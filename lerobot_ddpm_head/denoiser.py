"""The denoising networks f_θ(x_t, t, c) (an ε, x_0 or v predictor): timestep embedding, FiLM conditioning, a U-Net and a fast MLP.

Both networks share one signature::

    forward(x_t: (B, horizon, action_dim), t: (B,) long, cond: (B, cond_dim)) -> (B, horizon, action_dim)

and condition on the diffusion step and the observation the same way: the sinusoidal embedding of t
(Vaswani et al. 2017, as in DDPM) goes through a small MLP and is concatenated with the observation
features c; FiLM (Perez et al. 2018) turns that vector into a per-channel scale γ and shift β applied
inside every residual block: h ← γ ⊙ h + β.

* :class:`ConditionalUnet1d` is Diffusion Policy's design (Chi et al. 2023): 1-d convolutions over the
  time axis of the action chunk, downsampled by 2 at every stage but the last, with skip connections.
Everything that depends on (t, c) alone (the time embedding and every block's FiLM parameters) is split
out as ``condition(t, c)``, so that a sampler computes it for all its steps at once (:func:`prepare`) and
each denoising step runs only the trunk: ``forward(x, t, c) == forward_conditioned(x, condition(t, c))``.

* :class:`ConditionalMlp` flattens the chunk and runs a stack of FiLM residual MLP blocks: far fewer
  FLOPs, and a handful of large matrix products, which is what a CPU runs fast at batch size 1.

The networks have no default sizes: they come from ``DdpmHeadConfig`` (one source of truth). They run in
the dtype of their parameters (``.to(torch.bfloat16)`` works); the caller hands them inputs in that dtype.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn


class SinusoidalPosEmb(nn.Module):
    """t ↦ [sin(t ω_k), cos(t ω_k)], ω_k = 10000^(-k / (d/2 - 1)): (B,) -> (B, dim)."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"diffusion_step_embed_dim={dim} must be even.")
        self.register_buffer("freqs", self._freqs(dim // 2, torch.device("cpu")), persistent=False)

    @staticmethod
    def _freqs(half: int, device: torch.device) -> Tensor:
        return torch.exp(-math.log(10000) * torch.arange(half, dtype=torch.float32, device=device) / max(half - 1, 1))

    def forward(self, t: Tensor) -> Tensor:
        """Angles in float32 whatever the module's dtype (ω_k rounded to bf16 would shift t ω_k by up to ~0.2 rad
        at t = 99); the embedding comes out in the module's dtype (that of `freqs`, cast by `.to(dtype)`)."""
        freqs = self.freqs if self.freqs.dtype == torch.float32 else self._freqs(len(self.freqs), self.freqs.device)
        args = t.float()[:, None] * freqs[None, :]  # (B, dim/2)
        return torch.cat([args.sin(), args.cos()], dim=-1).to(self.freqs.dtype)  # (B, dim)


def timestep_encoder(dim: int) -> nn.Sequential:
    """Sinusoidal embedding followed by a 2-layer MLP (Mish), as in Diffusion Policy: (B,) -> (B, dim)."""
    return nn.Sequential(SinusoidalPosEmb(dim), nn.Linear(dim, dim * 4), nn.Mish(), nn.Linear(dim * 4, dim))


class Conv1dBlock(nn.Sequential):
    """Conv1d → GroupNorm → Mish: (B, C_in, T) -> (B, C_out, T)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int):
        super().__init__(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )


class FilmResidualBlock1d(nn.Module):
    """Two conv blocks with FiLM from the conditioning vector in between, plus a residual path.

    x: (B, C_in, T), cond: (B, cond_dim) -> (B, C_out, T).
    """

    def __init__(
        self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int, n_groups: int, film_scale: bool
    ):
        super().__init__()
        self.out_channels = out_channels
        self.film_scale = film_scale
        self.conv1 = Conv1dBlock(in_channels, out_channels, kernel_size, n_groups)
        self.conv2 = Conv1dBlock(out_channels, out_channels, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, out_channels * (2 if film_scale else 1)))
        self.residual = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def film_params(self, cond: Tensor) -> Tensor:
        return self.film(cond)  # (B, C_out or 2 C_out)

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        """film: this block's precomputed FiLM output (B, C_out or 2 C_out), see :meth:`film_params`."""
        h = self.conv1(x)  # (B, C_out, T)
        film = film.unsqueeze(-1)  # (B, C_out or 2 C_out, 1)
        if self.film_scale:
            gamma, beta = film.chunk(2, dim=1)
            h = gamma * h + beta
        else:
            h = h + film
        return self.conv2(h) + self.residual(x)


class ConditionalUnet1d(nn.Module):
    """FiLM-conditioned temporal U-Net over an action chunk (Diffusion Policy, Chi et al. 2023, §3.3).

    Stage k has ``down_dims[k]`` channels; every stage but the last halves the time axis, so
    ``horizon`` must be a multiple of 2^(len(down_dims) - 1) (checked by the config).
    """

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        *,
        down_dims: tuple[int, ...],
        kernel_size: int,
        n_groups: int,
        diffusion_step_embed_dim: int,
        film_scale: bool,
    ):
        super().__init__()
        self.time_encoder = timestep_encoder(diffusion_step_embed_dim)
        film_dim = diffusion_step_embed_dim + cond_dim

        def block(c_in: int, c_out: int) -> FilmResidualBlock1d:
            return FilmResidualBlock1d(c_in, c_out, film_dim, kernel_size, n_groups, film_scale)

        dims = [action_dim, *down_dims]
        n_stages = len(down_dims)
        self.down = nn.ModuleList()
        for k, (c_in, c_out) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            last = k == n_stages - 1
            self.down.append(
                nn.ModuleList(
                    [
                        block(c_in, c_out),
                        block(c_out, c_out),
                        nn.Conv1d(c_out, c_out, 3, stride=2, padding=1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        self.up = nn.ModuleList()
        for c_out, c_in in reversed(list(zip(down_dims[:-1], down_dims[1:], strict=True))):
            # input: the current features (c_in) concatenated with the skip connection (c_in)
            self.up.append(
                nn.ModuleList(
                    [
                        block(c_in * 2, c_out),
                        block(c_out, c_out),
                        nn.ConvTranspose1d(c_out, c_out, 4, stride=2, padding=1),
                    ]
                )
            )
        self.final = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups), nn.Conv1d(down_dims[0], action_dim, 1)
        )

    def blocks(self) -> list[FilmResidualBlock1d]:
        """Every FiLM block, in the order :meth:`forward_film` consumes their parameters."""
        out = []
        for block1, block2, _ in self.down:
            out += [block1, block2]
        out += list(self.mid)
        for block1, block2, _ in self.up:
            out += [block1, block2]
        return out

    def condition(self, t: Tensor, cond: Tensor) -> list[Tensor]:
        """Everything that depends on (t, c) only: the FiLM parameters of every block, (B, ·) each.

        A sampler computes them for all its steps in one batch, once per chunk (see :func:`prepare`).
        """
        film = torch.cat([self.time_encoder(t), cond], dim=-1)  # (B, embed + cond_dim)
        return [block.film_params(film) for block in self.blocks()]

    def forward_conditioned(self, x_t: Tensor, films: list[Tensor]) -> Tensor:
        x = x_t.transpose(1, 2)  # (B, A, T)
        films = iter(films)
        skips = []
        for block1, block2, downsample in self.down:
            x = block2(block1(x, next(films)), next(films))
            skips.append(x)
            x = downsample(x)  # (B, C, T / 2) except at the last stage
        for block in self.mid:
            x = block(x, next(films))
        for block1, block2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)  # (B, 2 C, T_k); the first stage's skip is never used
            x = upsample(block2(block1(x, next(films)), next(films)))  # (B, C', 2 T_k)
        return self.final(x).transpose(1, 2)  # (B, T, A)

    def forward(self, x_t: Tensor, t: Tensor, cond: Tensor) -> Tensor:
        return self.forward_conditioned(x_t, self.condition(t, cond))


class FilmResidualMlpBlock(nn.Module):
    """LayerNorm → FiLM → SiLU → Linear → SiLU → Linear, with a residual: (B, D), (B, cond) -> (B, D)."""

    def __init__(self, dim: int, cond_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.film = nn.Linear(cond_dim, 2 * dim)
        self.fc1 = nn.Linear(dim, dim)
        self.fc2 = nn.Linear(dim, dim)

    def film_params(self, cond: Tensor) -> Tensor:
        return self.film(cond)  # (B, 2 D)

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        gamma, beta = film.chunk(2, dim=-1)  # (B, D) each
        h = self.norm(x) * (1 + gamma) + beta
        h = self.fc2(F.silu(self.fc1(F.silu(h))))
        return x + h


class ConditionalMlp(nn.Module):
    """A FiLM-conditioned residual MLP over the flattened action chunk: the fast denoiser for CPU loops.

    (B, T, A) -> flatten -> Linear(T·A, D) -> ``num_blocks`` × FilmResidualMlpBlock -> Linear(D, T·A).
    """

    def __init__(
        self,
        action_dim: int,
        horizon: int,
        cond_dim: int,
        *,
        hidden_dim: int,
        num_blocks: int,
        diffusion_step_embed_dim: int,
    ):
        super().__init__()
        self.horizon, self.action_dim = horizon, action_dim
        self.time_encoder = timestep_encoder(diffusion_step_embed_dim)
        film_dim = diffusion_step_embed_dim + cond_dim
        self.cond_proj = nn.Sequential(nn.Linear(film_dim, hidden_dim), nn.SiLU())
        self.inp = nn.Linear(horizon * action_dim + hidden_dim, hidden_dim)
        self.blocks = nn.ModuleList([FilmResidualMlpBlock(hidden_dim, hidden_dim) for _ in range(num_blocks)])
        self.out_norm = nn.LayerNorm(hidden_dim)
        self.out = nn.Linear(hidden_dim, horizon * action_dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def condition(self, t: Tensor, cond: Tensor) -> list[Tensor]:
        """Everything that depends on (t, c) only: [c', FiLM of block 1, ..., FiLM of block n], (B, ·) each."""
        c = self.cond_proj(torch.cat([self.time_encoder(t), cond], dim=-1))  # (B, D)
        return [c, *(block.film_params(c) for block in self.blocks)]

    def forward_conditioned(self, x_t: Tensor, films: list[Tensor]) -> Tensor:
        c, *block_films = films
        h = self.inp(torch.cat([x_t.flatten(1), c], dim=-1))  # (B, D)
        for block, film in zip(self.blocks, block_films, strict=True):
            h = block(h, film)
        return self.out(F.silu(self.out_norm(h))).view(-1, self.horizon, self.action_dim)  # (B, T, A)

    def forward(self, x_t: Tensor, t: Tensor, cond: Tensor) -> Tensor:
        return self.forward_conditioned(x_t, self.condition(t, cond))


def prepare(denoiser: ConditionalMlp | ConditionalUnet1d, cond: Tensor, timesteps: Tensor):
    """A sampler's ``denoise(x_t, t)`` for a fixed condition, with all (t, c) work done up front.

    cond: (B, C); timesteps: (n,) the training timesteps the sampler will visit. The conditioning of all n
    steps is computed as one batch of n·B rows, so a step costs only the trunk's work on x_t. Returns a
    callable that is exactly ``lambda x_t, t: denoiser(x_t, t, cond)`` at those timesteps.
    """
    n, B = len(timesteps), cond.shape[0]
    t_all = timesteps.repeat_interleave(B)  # (n B,)
    films = denoiser.condition(t_all, cond.repeat(n, 1))  # list of (n B, ·)
    per_step = [list(step) for step in zip(*(f.unflatten(0, (n, B)).unbind(0) for f in films), strict=True)]
    index = {int(t): k for k, t in enumerate(timesteps.tolist())}

    def denoise(x_t: Tensor, t: Tensor) -> Tensor:
        return denoiser.forward_conditioned(x_t, per_step[index[t.item() if t.numel() == 1 else int(t[0])]])

    return denoise

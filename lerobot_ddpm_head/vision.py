"""Image encoders: a trunk (a small CNN or a torchvision ResNet), spatial-softmax keypoints, a linear layer.

(N, 3, H, W) normalised images -> (N, 2 K) features, K = ``spatial_softmax_num_keypoints``.
Diffusion Policy's recipe (Chi et al. 2023, §3.2, after Levine et al. 2016 for the keypoints):
BatchNorm is swapped for GroupNorm, which behaves the same in training and evaluation and with an EMA of
the weights; a random crop (a centre crop at evaluation) is its augmentation. A random shift (DrQ, Yarats
et al. 2021: pad by a few pixels, crop back at a random offset, per sample) can be added; it runs in
training only, so in evaluation the same image always gives the same features.

Trunks (``vision_backbone``):

* ``"fast_cnn"``: four 3x3 convolutions (strides 2, 2, 2, 1; channels ``fast_cnn_channels``, by default
  32, 32, 64, 64), GroupNorm and ReLU after each: a 96x96 image becomes a 12x12 map, 64x64 an 8x8 one.
  About 0.07 M parameters, built for training on a CPU (``scripts/benchmark_latency.py`` measures its cost).
* ``"resnet18"`` (any torchvision ``resnet*``): LeRobot diffusion's trunk, without its avgpool and fc.

Weights are never downloaded: ``pretrained_backbone_weights`` is a path to a local torchvision state dict.
Pretrained weights keep their BatchNorm layers (``use_group_norm=False``): a fresh GroupNorm would replace
the loaded normalisation weights, so the config refuses that combination and so does :class:`RgbEncoder`.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

FAST_CNN = "fast_cnn"


class SpatialSoftmax(nn.Module):
    """Feature maps (N, C, H, W) -> K expected 2-d keypoint coordinates in [-1, 1]: (N, K, 2).

    A 1x1 convolution maps C channels to K, a softmax over the H·W positions of each channel gives a
    distribution, and its mean position is the keypoint.
    """

    def __init__(self, in_channels: int, height: int, width: int, num_keypoints: int):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("pos", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1), persistent=False)  # (HW, 2)

    def forward(self, features: Tensor) -> Tensor:
        logits = self.proj(features).flatten(2)  # (N, K, HW)
        return F.softmax(logits, dim=-1) @ self.pos  # (N, K, 2)


def random_shift(x: Tensor, pad: int, generator: torch.Generator | None = None) -> Tensor:
    """DrQ's augmentation: replicate-pad (N, C, H, W) by `pad` pixels, crop each sample back to H x W at its
    own random offset in [0, 2 pad]² (an integer shift of up to ±pad pixels)."""
    N, _, H, W = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")  # (N, C, H + 2p, W + 2p)
    top = torch.randint(0, 2 * pad + 1, (N, 1, 1), generator=generator).to(x.device)
    left = torch.randint(0, 2 * pad + 1, (N, 1, 1), generator=generator).to(x.device)
    rows = top + torch.arange(H, device=x.device).view(1, H, 1)  # (N, H, 1)
    cols = left + torch.arange(W, device=x.device).view(1, 1, W)  # (N, 1, W)
    n = torch.arange(N, device=x.device).view(N, 1, 1)
    return padded.permute(0, 2, 3, 1)[n, rows, cols].permute(0, 3, 1, 2)  # (N, C, H, W)


def fast_cnn(in_channels: int, channels: tuple[int, ...], use_group_norm: bool = True) -> nn.Sequential:
    """3x3 convolutions, stride 2 but the last (stride 1), each followed by GroupNorm (or BatchNorm) and ReLU."""
    layers: list[nn.Module] = []
    c_in = in_channels
    for i, c in enumerate(channels):
        stride = 1 if i == len(channels) - 1 and len(channels) > 1 else 2
        norm = nn.GroupNorm(max(1, min(8, c // 8)), c) if use_group_norm else nn.BatchNorm2d(c)
        layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=stride, padding=1), norm, nn.ReLU()]
        c_in = c
    return nn.Sequential(*layers)


def _replace_batchnorm_with_groupnorm(module: nn.Module) -> None:
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, nn.GroupNorm(max(child.num_features // 16, 1), child.num_features))
        else:
            _replace_batchnorm_with_groupnorm(child)


def _load_backbone(name: str, weights_path: str | None) -> nn.Module:
    import torchvision

    if not name.startswith("resnet") or not hasattr(torchvision.models, name):
        raise ValueError(f"`vision_backbone`={name!r} is not a torchvision ResNet; use e.g. 'resnet18' or 'fast_cnn'.")
    net = getattr(torchvision.models, name)(weights=None)
    if weights_path is not None:
        path = Path(weights_path).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"`pretrained_backbone_weights`={weights_path!r} is not a file. ddpm_head never downloads weights: "
                "pass the path of a local torchvision state dict (e.g. resnet18-f37072fd.pth), or None for random init."
            )
        state = torch.load(path, map_location="cpu", weights_only=True)
        missing, unexpected = net.load_state_dict(state, strict=False)
        if [k for k in missing if not k.startswith("fc.")]:
            raise ValueError(f"{path} does not hold {name} weights: missing {missing[:5]} ...")
    return net


class RgbEncoder(nn.Module):
    """Resize (optional) → crop (random in training, centre in eval) → random shift (training only) →
    trunk → keypoints → linear."""

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        backbone: str = "resnet18",
        pretrained_backbone_weights: str | None = None,
        resize_shape: tuple[int, int] | None = None,
        crop_shape: tuple[int, int] | None = None,
        crop_is_random: bool = True,
        use_group_norm: bool = True,
        num_keypoints: int = 32,
        random_shift_pad: int = 0,
        fast_cnn_channels: tuple[int, ...] = (32, 32, 64, 64),
    ):
        super().__init__()
        if pretrained_backbone_weights is not None and use_group_norm:
            raise ValueError(
                f"`pretrained_backbone_weights`={pretrained_backbone_weights!r} with `use_group_norm`=True would replace "
                "the loaded BatchNorm layers by freshly initialised GroupNorm; pass use_group_norm=False."
            )
        self.resize_shape = tuple(resize_shape) if resize_shape is not None else None
        self.crop_shape = tuple(crop_shape) if crop_shape is not None else None
        self.crop_is_random = crop_is_random
        self.random_shift_pad = int(random_shift_pad)
        if backbone == FAST_CNN:
            if pretrained_backbone_weights is not None:
                raise ValueError("`pretrained_backbone_weights` is for torchvision ResNets, not 'fast_cnn'.")
            self.trunk = fast_cnn(image_shape[0], tuple(fast_cnn_channels), use_group_norm)
        else:
            net = _load_backbone(backbone, pretrained_backbone_weights)
            if use_group_norm:
                _replace_batchnorm_with_groupnorm(net)
            self.trunk = nn.Sequential(*list(net.children())[:-2])  # drop avgpool and fc
        h, w = self.crop_shape or self.resize_shape or image_shape[1:]
        with torch.no_grad():  # in eval mode: a BatchNorm trunk must not fold this zero image into its running stats
            fmap = self.trunk.eval()(torch.zeros(1, image_shape[0], h, w))  # (1, C, h', w')
        self.trunk.train()
        if fmap.shape[2] * fmap.shape[3] == 1:
            raise ValueError(
                f"images of {h}x{w} give the {backbone} trunk a 1x1 feature map, where spatial-softmax keypoints are "
                "constant and the trunk gets no gradient; use larger images (--policy.resize_shape, a larger "
                "--policy.crop_shape) or --policy.vision_backbone=fast_cnn."
            )
        self.pool = SpatialSoftmax(fmap.shape[1], fmap.shape[2], fmap.shape[3], num_keypoints)
        self.feature_dim = 2 * num_keypoints
        # A linear map of the keypoints, no ReLU after it (Diffusion Policy has one): where a view barely changes
        # between frames (a fixed maze with a 3 px goal marker) the keypoints are nearly constant at first, every
        # ReLU unit can settle below zero, and then no gradient ever reaches the trunk again. Measured: a
        # Medium-from-pixels policy trained with it had all 64 features at exactly 0 on every frame.
        self.out = nn.Sequential(nn.Linear(self.feature_dim, self.feature_dim))

    def _crop(self, x: Tensor, generator: torch.Generator | None) -> Tensor:
        ch, cw = self.crop_shape
        H, W = x.shape[-2:]
        if self.training and self.crop_is_random:
            top = int(torch.randint(0, H - ch + 1, (), generator=generator).item())
            left = int(torch.randint(0, W - cw + 1, (), generator=generator).item())
        else:
            top, left = (H - ch) // 2, (W - cw) // 2
        return x[..., top : top + ch, left : left + cw]

    def forward(self, images: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """(N, 3, H, W) -> (N, 2K). The random crop and shift draw from `generator` (CPU), or the global RNG."""
        x = images  # (N, 3, H, W)
        if self.resize_shape is not None and tuple(x.shape[-2:]) != self.resize_shape:
            x = F.interpolate(x, size=self.resize_shape, mode="bilinear", align_corners=False)
        if self.crop_shape is not None:
            x = self._crop(x, generator)
        if self.training and self.random_shift_pad > 0:
            x = random_shift(x, self.random_shift_pad, generator)
        keypoints = self.pool(self.trunk(x))  # (N, K, 2)
        return self.out(keypoints.flatten(1))  # (N, 2K)

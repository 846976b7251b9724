"""Observation augmentation for training (ZSON's "weak" augmentation): colour jitter
then a random shift of up to ``pad`` pixels, as batched torch ops drawn from a
``torch.Generator`` so a seed reproduces them.

Images are (B, 3, h, w) float in [0, 1]. Jitter factors are drawn per *group*:
for a T·N time-major rollout, ZSON applies one jitter per environment across its T
frames, so ``group = row % N``; shifts are drawn per image. Jitter follows
torchvision's ``ColorJitter`` maths (brightness, contrast, saturation scale by
U[1−s, 1+s], hue shifts by U[−s, s] turns) in a fixed order
brightness → contrast → saturation → hue (torchvision permutes the order randomly).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

#: ITU-R 601 luma weights, as torchvision's ``rgb_to_grayscale``.
LUMA = (0.2989, 0.587, 0.114)
#: Hue sectors of the HSV hexcone.
HUE_SECTORS = 6


@dataclass(frozen=True)
class AugmentConfig:
    """Strengths of :class:`ImageAugment` (ZSON ``WeakAugmentation``)."""

    brightness: float = 0.3
    """Brightness factor drawn from U[1 − b, 1 + b]."""
    contrast: float = 0.3
    """Contrast factor drawn from U[1 − c, 1 + c] (blend with the mean grey level)."""
    saturation: float = 0.3
    """Saturation factor drawn from U[1 − s, 1 + s] (blend with the grey image)."""
    hue: float = 0.3
    """Hue shift drawn from U[−h, h] in turns; at most 0.5."""
    shift_pad: int = 4
    """Random shift: replicate-pad by this many pixels and crop back at a random offset."""

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0 <= self.hue <= 0.5:
            raise ValueError(f"AugmentConfig.hue must be in [0, 0.5], got {self.hue}")
        if self.shift_pad < 0:
            raise ValueError(f"AugmentConfig.shift_pad must be >= 0, got {self.shift_pad}")


def grayscale(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, h, w) → (B, 1, h, w) luma."""
    r, g, b = x.unbind(1)
    return (LUMA[0] * r + LUMA[1] * g + LUMA[2] * b).unsqueeze(1)


def rgb_to_hsv(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, h, w) RGB in [0, 1] → HSV with hue in [0, 1) turns."""
    r, g, b = x.unbind(1)
    maxc, minc = x.max(dim=1).values, x.min(dim=1).values
    chroma = maxc - minc
    flat = chroma == 0
    s = chroma / torch.where(maxc == 0, torch.ones_like(maxc), maxc)
    c = torch.where(flat, torch.ones_like(chroma), chroma)
    rc, gc, bc = (maxc - r) / c, (maxc - g) / c, (maxc - b) / c
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(flat, torch.zeros_like(h), h)
    h = torch.remainder(h / HUE_SECTORS, 1.0)
    return torch.stack([h, s, maxc], dim=1)


def hsv_to_rgb(x: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`rgb_to_hsv`."""
    h, s, v = x.unbind(1)
    h6 = h * HUE_SECTORS
    sector = torch.floor(h6)
    f = h6 - sector
    sector = sector.long() % HUE_SECTORS
    p = (v * (1 - s)).clamp(0, 1)
    q = (v * (1 - s * f)).clamp(0, 1)
    t = (v * (1 - s * (1 - f))).clamp(0, 1)
    # (r, g, b) per hexcone sector 0..5
    table = torch.stack([
        torch.stack([v, t, p]), torch.stack([q, v, p]), torch.stack([p, v, t]),
        torch.stack([p, q, v]), torch.stack([t, p, v]), torch.stack([v, p, q]),
    ])  # (6, 3, B, h, w)
    index = sector.unsqueeze(0).unsqueeze(0).expand(1, 3, *sector.shape)
    return torch.gather(table, 0, index).squeeze(0).transpose(0, 1)


def color_jitter(x: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor,
                 saturation: torch.Tensor, hue: torch.Tensor) -> torch.Tensor:
    """Apply per-image factors, each (B,), to x (B, 3, h, w) in [0, 1]."""
    view = (-1, 1, 1, 1)
    x = (x * brightness.view(view)).clamp(0, 1)
    mean = grayscale(x).mean(dim=(1, 2, 3), keepdim=True)
    x = (contrast.view(view) * x + (1 - contrast.view(view)) * mean).clamp(0, 1)
    x = (saturation.view(view) * x + (1 - saturation.view(view)) * grayscale(x)).clamp(0, 1)
    hsv = rgb_to_hsv(x)
    hsv = torch.cat([torch.remainder(hsv[:, :1] + hue.view(view), 1.0), hsv[:, 1:]], dim=1)
    return hsv_to_rgb(hsv)


def random_shift(x: torch.Tensor, offsets: torch.Tensor, pad: int) -> torch.Tensor:
    """Replicate-pad x (B, C, h, w) by ``pad`` and crop (h, w) at ``offsets`` (B, 2) long
    (row, col) in [0, 2·pad]: the image moves by ``pad − offset`` pixels."""
    if pad == 0:
        return x
    b, c, h, w = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    rows = offsets[:, 0, None] + torch.arange(h, device=x.device)  # (B, h)
    cols = offsets[:, 1, None] + torch.arange(w, device=x.device)  # (B, w)
    batch = torch.arange(b, device=x.device)[:, None, None]
    return padded.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)


class ImageAugment:
    """Seeded batch augmentation; call as ``augment(images, num_groups)``.

    Usable as the ``augment`` argument of :class:`a2train.policy.ZSONPolicy`:
    with B = T·N rows time-major and ``num_groups = N``, the jitter is shared by
    the T frames of an environment.
    """

    def __init__(self, cfg: AugmentConfig, generator: torch.Generator):
        self.cfg = cfg
        self.generator = generator

    def _uniform(self, n: int, low: float, high: float, device) -> torch.Tensor:
        u = torch.rand(n, generator=self.generator, device=self.generator.device)
        return (low + (high - low) * u).to(device)

    def __call__(self, images: torch.Tensor, num_groups: int | None = None) -> torch.Tensor:
        b = images.size(0)
        groups = b if num_groups is None else num_groups
        if b % groups:
            raise ValueError(f"ImageAugment: batch of {b} images is not a whole number of {groups} groups")
        cfg, dev = self.cfg, images.device
        group = torch.arange(b, device=dev) % groups
        factors = [self._uniform(groups, 1 - s, 1 + s, dev)[group] for s in (cfg.brightness, cfg.contrast, cfg.saturation)]
        hue = self._uniform(groups, -cfg.hue, cfg.hue, dev)[group]
        out = color_jitter(images, *factors, hue)
        offsets = torch.randint(0, 2 * cfg.shift_pad + 1, (b, 2), generator=self.generator, device=self.generator.device)
        return random_shift(out, offsets.to(dev), cfg.shift_pad)

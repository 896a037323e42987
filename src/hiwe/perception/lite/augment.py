"""The lite pointer's training-time image augmentation: photometric jitter and whole-cell shifts."""

from __future__ import annotations

import numpy as np


def _shift(x, dy: int, dx: int):
    """``x`` (..., H, W) moved by (dy, dx) pixels, zeros shifted in."""
    import torch.nn.functional as F

    h, w = x.shape[-2:]
    pad = (max(dx, 0), max(-dx, 0), max(dy, 0), max(-dy, 0))
    return F.pad(x, pad)[..., max(-dy, 0):max(-dy, 0) + h, max(-dx, 0):max(-dx, 0) + w]


def augment(imgs, covers: list, rows: list[int], rng: np.random.Generator, stride: int, max_shift: int):
    """Photometric jitter (brightness, per-channel gain, gamma, offset, pixel noise: what a real camera and room
    vary) of the (B, 3, S, S) images, and a random shift of each image by whole heatmap cells (camera placement),
    applied to its rows' coverage targets too. Returns (images, coverage list)."""
    import torch

    b = imgs.shape[0]
    gain = rng.uniform(0.65, 1.35, (b, 1, 1, 1)) * rng.uniform(0.9, 1.1, (b, 3, 1, 1))
    gamma = torch.from_numpy(rng.uniform(0.75, 1.35, (b, 1, 1, 1))).float()
    bias = torch.from_numpy(rng.uniform(-0.06, 0.06, (b, 1, 1, 1))).float()
    imgs = (imgs.clamp_min(1e-4) ** gamma * torch.from_numpy(gain).float() + bias
            + torch.randn(imgs.shape) * rng.uniform(0.0, 0.03)).clamp(0, 1)
    if max_shift <= 0:
        return imgs, covers
    cells = rng.integers(-max_shift, max_shift + 1, (b, 2))
    out = imgs.clone()
    for i, (cy, cx) in enumerate(cells):
        out[i] = _shift(imgs[i], int(cy) * stride, int(cx) * stride)
    covers = [_shift(torch.from_numpy(c), int(cells[r][0]), int(cells[r][1])).numpy() for c, r in zip(covers, rows)]
    return out, covers

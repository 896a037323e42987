"""The keyframe policy network (an RVT-2-like design sized for a CPU, written here from the paper's description).

Input per sample: the three orthographic views (3, C, R, R) of :mod:`hiwe.bc.views`, the instruction's hashed words,
and the robot's own state (gripper open, TCP position in cube coordinates). A shared convolutional stem turns each
view into (R/8)^2 tokens; with one language token and one state token they pass through a transformer; a decoder
with skip connections gives a translation heatmap per view (logits over its R x R pixels). Features pooled under
each view's heatmap, with the language and state tokens, feed the heads: rotation as three Euler angles (``xyz``,
``rot_bins`` bins each), the gripper's open state (2 classes) and whether the motion to the keyframe is a straight
line that may touch objects (2 classes; RVT's "ignore collisions").
"""

from __future__ import annotations

import zlib

import numpy as np

from hiwe.bc.views import CHANNELS
from hiwe.deps import require

torch = require("torch", "vlm")
nn = torch.nn
F = torch.nn.functional


def hash_words(text: str, vocab: int) -> list[int]:
    """The instruction's lower-cased words as stable hashed ids in [0, vocab) (crc32; at least one id)."""
    words = "".join(ch if ch.isalnum() else " " for ch in text.lower()).split()
    return [zlib.crc32(w.encode()) % vocab for w in words] or [0]


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Module:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(4, cout), nn.GELU())


class KeyframePolicy(nn.Module):
    """Views + instruction + state -> (heatmap logits (B, 3, R, R), rotation logits (B, 3, rot_bins), gripper
    logits (B, 2), linear logits (B, 2)).

    Args:
        res: view resolution R (a multiple of 8).
        width: token width; ``layers``, ``heads``: the transformer's.
        vocab: hashed-word vocabulary; ``rot_bins``: bins per Euler angle (72 = 5 degrees).
    """

    def __init__(self, res: int = 64, width: int = 128, layers: int = 4, heads: int = 4, vocab: int = 2048,
                 rot_bins: int = 72) -> None:
        super().__init__()
        if res % 8:
            raise ValueError(f"res must be a multiple of 8, got {res}")
        self.res, self.width, self.vocab, self.rot_bins = res, width, vocab, rot_bins
        self.s1, self.s2, self.s3 = _conv(CHANNELS, 16), _conv(16, 32, 2), _conv(32, 64, 2)
        self.s4 = _conv(64, width, 2)  # (R/8)^2 tokens per view
        n = (res // 8) ** 2
        self.pos = nn.Parameter(torch.randn(1, 1, n, width) * 0.02)
        self.view = nn.Parameter(torch.randn(1, 3, 1, width) * 0.02)
        self.words = nn.EmbeddingBag(vocab, width, mode="mean")
        self.state = nn.Linear(4, width)
        layer = nn.TransformerEncoderLayer(width, heads, 2 * width, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.up3, self.d3 = nn.ConvTranspose2d(width, 64, 2, 2), _conv(128, 64)
        self.up2, self.d2 = nn.ConvTranspose2d(64, 32, 2, 2), _conv(64, 32)
        self.up1, self.d1 = nn.ConvTranspose2d(32, 16, 2, 2), _conv(32, 16)
        self.heat = nn.Conv2d(16, 1, 1)
        self.head = nn.Sequential(nn.Linear(3 * 16 + 2 * width, 256), nn.GELU(),
                                  nn.Linear(256, 3 * rot_bins + 4))

    def forward(self, views, words, offsets, state):
        """``views`` (B, 3, C, R, R); ``words``/``offsets`` the EmbeddingBag inputs of B instructions; ``state``
        (B, 4)."""
        b, r = views.shape[0], self.res
        f1 = self.s1(views.reshape(b * 3, CHANNELS, r, r))
        f2 = self.s2(f1)
        f3 = self.s3(f2)
        f4 = self.s4(f3)  # (3B, W, R/8, R/8)
        tok = f4.flatten(2).transpose(1, 2).reshape(b, 3, -1, self.width) + self.pos + self.view
        lang = self.words(words, offsets)[:, None]
        st = self.state(state)[:, None]
        seq = self.encoder(torch.cat([lang, st, tok.reshape(b, -1, self.width)], dim=1))
        lang, st, tok = seq[:, 0], seq[:, 1], seq[:, 2:]
        g = tok.reshape(b * 3, -1, self.width).transpose(1, 2).reshape(b * 3, self.width, r // 8, r // 8)
        y = self.d3(torch.cat([self.up3(g), f3], 1))
        y = self.d2(torch.cat([self.up2(y), f2], 1))
        y = self.d1(torch.cat([self.up1(y), f1], 1))  # (3B, 16, R, R)
        heat = self.heat(y).reshape(b, 3, r * r)
        attn = heat.softmax(-1).reshape(b * 3, 1, r * r)
        pooled = (y.flatten(2) * attn).sum(-1).reshape(b, 3 * 16)
        out = self.head(torch.cat([pooled, lang, st], 1))
        rot = out[:, : 3 * self.rot_bins].reshape(b, 3, self.rot_bins)
        return heat.reshape(b, 3, r, r), rot, out[:, -4:-2], out[:, -2:]

    def config(self) -> dict:
        """Constructor arguments (saved with the weights)."""
        return {"res": self.res, "width": self.width, "layers": len(self.encoder.layers),
                "heads": self.encoder.layers[0].self_attn.num_heads, "vocab": self.vocab, "rot_bins": self.rot_bins}


def word_batch(texts: list[str], vocab: int):
    """EmbeddingBag inputs (flat ids, offsets) of a batch of instructions."""
    ids = [hash_words(t, vocab) for t in texts]
    offsets = np.cumsum([0] + [len(i) for i in ids[:-1]])
    return torch.tensor([x for i in ids for x in i], dtype=torch.long), torch.tensor(offsets, dtype=torch.long)


def heatmap_targets(uv: np.ndarray, res: int, sigma: float = 1.5) -> np.ndarray:
    """(B, 3, 2) pixel coordinates -> (B, 3, R, R) Gaussian target distributions (each sums to 1)."""
    g = np.arange(res, dtype=np.float64)
    du = (g[None, None, None, :] - uv[..., 0, None, None]) ** 2
    dv = (g[None, None, :, None] - uv[..., 1, None, None]) ** 2
    t = np.exp(-(du + dv) / (2 * sigma**2))
    return (t / np.maximum(t.sum((-1, -2), keepdims=True), 1e-12)).astype(np.float32)


def decode_position(heat: np.ndarray) -> np.ndarray:
    """(3, R, R) heatmap logits -> (3,) cube-voxel coordinates (x, y, z indices, continuous): the voxel whose three
    projections score highest in sum of log-probabilities, refined by the soft-argmax of its 3 x 3 x 3 neighbours.

    Voxel (i, j, k) (x, y, z increasing) projects to top pixel (u=j, v=i), front (u=j, v=R-1-k), side (u=i, v=R-1-k).
    """
    r = heat.shape[-1]
    logp = heat.reshape(3, -1) - np.logaddexp.reduce(heat.reshape(3, -1), axis=1, keepdims=True)
    top, front, side = (lp.reshape(r, r) for lp in logp)
    zf = np.arange(r)[::-1]
    score = top[:, :, None] + front[zf][:, :].T[None, :, :] + side[zf].T[:, None, :]  # (x, y, z)
    i, j, k = np.unravel_index(int(np.argmax(score)), score.shape)
    lo = [max(a - 1, 0) for a in (i, j, k)]
    hi = [min(a + 2, r) for a in (i, j, k)]
    local = score[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    w = np.exp(local - local.max())
    w /= w.sum()
    idx = np.stack(np.meshgrid(*(np.arange(a, b) for a, b in zip(lo, hi)), indexing="ij"), -1)
    return (idx * w[..., None]).reshape(-1, 3).sum(0)

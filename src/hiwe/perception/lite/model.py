"""The lite pointer's network: a small CPU model that reads an RGB image and an instruction and returns, per object
name it knows, whether the instruction asks for it and where it is in the image.

- **Text** (:class:`TextEncoder`): words and character trigrams of the lower-cased text hashed into
  ``text_buckets`` buckets, an embedding bag (mean), trained from scratch on the generated instructions with word
  dropout; with ``text="minilm+hashed"`` (the shipped checkpoint's since data v3) plus a learned projection of
  the text's frozen pretrained sentence embedding (all-MiniLM-L6-v2, :mod:`hiwe.perception.lite.sentence`), so
  that a paraphrase is understood through what the pretrained encoder knows of its words, not only through the
  words and trigrams it shares with the training phrasings. In training the hashed part of a row is then dropped
  with probability ``sentence_only`` so that the sentence embedding alone must carry the instruction. Then two
  linear layers.
- **Relevance**: from the instruction's embedding alone, one logit per name of the vocabulary (the answer names
  seen in training): which objects the answer must name. Multi-label (sigmoid).
- **Where** (:class:`LitePointNet`): a 4-stage convolutional encoder (stride 8) of the image resized to
  ``image_size``, plus normalised pixel coordinates; the features are modulated (FiLM) by the embeddings of the
  instruction and of the object's name, and a 1 x 1 head gives a heatmap of logits per name, at 1/8 resolution
  or (``stride=4``) after one decoder step that joins the FiLM-modulated stride-4 stage.

Images: (B, 3, S, S) float in [0, 1]; heatmaps (B, S/stride, S/stride). Needs torch (``pip install -e '.[vlm]'``, which
``make install`` does).
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass

import numpy as np

from hiwe.deps import require

torch = require("torch", extra="vlm")  # this module is imported only when the lite pointer is used
nn = torch.nn
F = torch.nn.functional


#: the text encoders :class:`TextEncoder` builds
TEXT_ENCODERS = ("hashed", "minilm+hashed")


@dataclass(frozen=True)
class LiteNetConfig:
    """Sizes of :class:`LitePointNet` (stored in every checkpoint)."""

    image_size: int = 128
    """images are resized to this square size, pixels (a multiple of 8)"""
    width: int = 32
    """channels of the first stage (doubled at the third)"""
    text_dim: int = 64
    """instruction and name embedding size"""
    text_buckets: int = 4096
    """hashed word / trigram buckets"""
    stride: int = 8
    """heatmap stride, pixels: 8 (the encoder's last stage) or 4 (one decoder step onto the stride-4 stage)"""
    text: str = "hashed"
    """text encoder: ``hashed`` (words and trigrams only) or ``minilm+hashed`` (plus the frozen sentence embedding)"""

    def __post_init__(self) -> None:
        if self.stride not in (4, 8):
            raise ValueError(f"stride must be 4 or 8, got {self.stride}")
        if self.text not in TEXT_ENCODERS:
            raise ValueError(f"text must be one of {', '.join(TEXT_ENCODERS)}, got {self.text!r}")
        if self.image_size % 8:
            raise ValueError(f"image_size must be a multiple of 8, got {self.image_size}")

    def as_dict(self) -> dict:
        """Plain data (JSON)."""
        return asdict(self)


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def text_features(text: str, buckets: int, words: list[str] | None = None) -> list[int]:
    """Hashed bucket ids of ``text``'s words and its words' character trigrams (lower case, letters only);
    ``words``: use these words instead of ``text``'s."""
    words = _words(text) if words is None else words
    grams = [f"w:{w}" for w in words]
    for w in words:
        padded = f"<{w}>"
        grams += [f"c:{padded[i:i + 3]}" for i in range(len(padded) - 2)]
    return [zlib.crc32(g.encode()) % buckets for g in grams] or [0]


def training_words(texts) -> frozenset[str]:
    """The words (lower case, letters only) of ``texts``: what a network's :attr:`TextEncoder.known` holds."""
    return frozenset(w for t in texts for w in _words(t))


class TextEncoder(nn.Module):
    """Hashed bag of words and trigrams (+ a projection of the frozen sentence embedding when ``sentence``) ->
    (B, text_dim) embedding.

    ``known``: the words of the training texts (:func:`training_words`; None for checkpoints made before it was
    recorded: every word is used). Out of training mode a word outside it is left out of the hashed part with its
    trigrams: its buckets were trained only by the words and trigrams it collides with, so it adds noise (measured on
    the held-out phrasings: 84.0 -> 87.2 % point accuracy for the shipped checkpoint, seeds unchanged). With the
    sentence embedding, a text without a known word gets a zero hashed part, as the sentence-only rows of training.
    """

    def __init__(self, buckets: int, dim: int, sentence: bool = False, sentence_only: float = 0.3) -> None:
        super().__init__()
        self.buckets = buckets
        self.bag = nn.EmbeddingBag(buckets, dim, mode="mean")
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, dim))
        self.sentence_only = sentence_only
        self.known: frozenset[str] | None = None
        if sentence:
            from hiwe.perception.lite.sentence import DIM, shared_encoder

            self.embedder = shared_encoder  # a function, not a submodule: the frozen encoder is not in state_dict
            self.project = nn.Linear(DIM, dim)
        else:
            self.project = None

    def forward(self, texts: list[str], word_dropout: float = 0.0):
        """(B, dim) embeddings; ``word_dropout``: in training, drop each word with this probability (one kept at
        least), so that no single word carries an instruction (and, with the sentence embedding, drop the hashed
        part of a row with probability ``sentence_only``)."""
        ids, offsets, blank = [], [], []
        for t in texts:
            offsets.append(len(ids))
            words = _words(t)
            if self.known is not None and not self.training:
                kept = [w for w in words if w in self.known]
                blank.append(not kept and self.project is not None)
                words = kept or ([] if self.project is not None else words)
            if word_dropout > 0 and self.training and len(words) > 1:
                keep = (torch.rand(len(words)) >= word_dropout).tolist()
                if not any(keep):
                    keep[int(torch.randint(len(words), (1,)))] = True
                words = [w for w, k in zip(words, keep) if k]
            ids += text_features(t, self.buckets, words)
        device = self.bag.weight.device
        x = self.bag(torch.tensor(ids, device=device), torch.tensor(offsets, device=device))
        if any(blank):
            x = x * torch.tensor([[0.0] if b else [1.0] for b in blank], device=device)
        if self.project is not None:
            if word_dropout > 0 and self.training and self.sentence_only > 0:
                keep = (torch.rand(len(texts), 1, device=device) >= self.sentence_only).float()
                x = x * keep / (1 - self.sentence_only)
            x = x + self.project(self.embedder()(texts).to(device))
        return self.mlp(x)


def _block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=1), nn.BatchNorm2d(cout), nn.ReLU(),
                         nn.Conv2d(cout, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU())


class LitePointNet(nn.Module):
    """The lite pointer's network (see the module docstring).

    Args:
        vocab: the object names it can answer, in order.
        config: sizes.
    """

    def __init__(self, vocab: list[str], config: LiteNetConfig | None = None) -> None:
        super().__init__()
        self.config = config or LiteNetConfig()
        c, d = self.config.width, self.config.text_dim
        self.vocab = list(vocab)
        self.text = TextEncoder(self.config.text_buckets, d, sentence=self.config.text == "minilm+hashed")
        self.relevance = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, len(self.vocab)))
        self.stem = nn.Sequential(_block(5, c, 2), _block(c, c, 2))  # stride 4
        self.deep = nn.Sequential(_block(c, 2 * c, 2), _block(2 * c, 2 * c, 1))  # stride 8
        self.film = nn.Linear(2 * d, 4 * c)  # (scale, shift) of the 2c deep channels
        self.context = nn.Sequential(nn.Conv2d(2 * c, 2 * c, 3, padding=2, dilation=2), nn.ReLU(),
                                     nn.Conv2d(2 * c, 2 * c, 3, padding=4, dilation=4), nn.ReLU())
        if self.config.stride == 4:
            self.film_skip = nn.Linear(2 * d, 2 * c)  # (scale, shift) of the c stride-4 channels
            self.up = nn.Sequential(nn.Conv2d(3 * c, c, 3, padding=1), nn.ReLU(), nn.Conv2d(c, c, 3, padding=1),
                                    nn.ReLU())
            self.head = nn.Conv2d(c, 1, 1)
        else:
            self.head = nn.Conv2d(2 * c, 1, 1)

    @property
    def grid(self) -> int:
        """Heatmap side, cells."""
        return self.config.image_size // self.config.stride

    def encode_image(self, images) -> tuple:
        """(B, 3, S, S) in [0, 1] -> image features: a tuple of (B, c, S/4, S/4) and (B, 2c, S/8, S/8) tensors
        (pixel coordinates appended as 2 input channels). Index them with :func:`select_features`."""
        b, _, h, w = images.shape
        ys = torch.linspace(-1, 1, h, device=images.device).view(1, 1, h, 1).expand(b, 1, h, w)
        xs = torch.linspace(-1, 1, w, device=images.device).view(1, 1, 1, w).expand(b, 1, h, w)
        skip = self.stem(torch.cat([images * 2 - 1, xs, ys], dim=1))
        return skip, self.deep(skip)

    def relevance_logits(self, instructions: list[str], word_dropout: float = 0.0):
        """(B, V) logits: does the instruction ask for each vocabulary name."""
        return self.relevance(self.text(instructions, word_dropout))

    def heatmaps(self, features: tuple, instructions: list[str], names: list[str], word_dropout: float = 0.0):
        """(B, S/stride, S/stride) logits of where ``names[i]`` is in image i, for ``instructions[i]`` (features
        from :meth:`encode_image`, one row per (image, name) pair)."""
        skip, deep = features
        cond = torch.cat([self.text(instructions, word_dropout), self.text(names)], dim=1)
        scale, shift = self.film(cond).chunk(2, dim=1)
        x = deep * (1 + scale[:, :, None, None]) + shift[:, :, None, None]
        x = x + self.context(x)
        if self.config.stride == 4:
            s2, b2 = self.film_skip(cond).chunk(2, dim=1)
            skip = skip * (1 + s2[:, :, None, None]) + b2[:, :, None, None]
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = self.up(torch.cat([x, skip], dim=1))
        return self.head(x)[:, 0]


def select_features(features: tuple, rows) -> tuple:
    """The rows ``rows`` (a list of image indices, repeats allowed) of :meth:`LitePointNet.encode_image`'s
    features."""
    return tuple(f[rows] for f in features)


def preprocess(rgb: np.ndarray, size: int):
    """(H, W, 3) uint8 -> (1, 3, size, size) float tensor in [0, 1] (bilinear resize)."""
    x = torch.from_numpy(np.array(rgb)).permute(2, 0, 1)[None].float() / 255.0
    return F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)


def mask_target(mask: np.ndarray, grid: int):
    """(grid, grid) float tensor: the fraction of each heatmap cell covered by the (H, W) bool ``mask``."""
    m = torch.from_numpy(np.array(mask, dtype=np.float32))[None, None]
    return F.adaptive_avg_pool2d(m, (grid, grid))[0, 0]

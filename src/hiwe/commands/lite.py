"""``hiwe data pointing`` (the lite pointer's generated dataset) and ``hiwe train pointer`` (its training run)."""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class PointingDataConfig:
    """Generate the pointing dataset: train and held-out splits (seeds, phrasing, colour-object, appearance)."""

    output_dir: str = "outputs/pointing_data"
    """where the splits are written (one directory each, with data.jsonl, images, masks, manifest.json)"""
    scenes: int = 40
    """scenes per task in the train split"""
    test_scenes: int = 0
    """scenes per task in each test split (0: a quarter of --scenes, at least 2)"""
    image_size: int = 128
    """rendered image size, pixels"""
    version: str = "v1"
    """data version recorded in every manifest (and in checkpoints trained on it)"""
    look: str = "plain"
    """training appearance: plain (colours, light, camera jitter, noise: the shipped checkpoint's) or textured (plus
    table and floor textures and clutter objects); test_appearance and test_clutter are held out either way"""

    def __post_init__(self) -> None:
        from hiwe.perception.lite.data import TRAIN_LOOKS

        if self.look not in TRAIN_LOOKS:
            raise ConfigError(f"--look must be one of {', '.join(TRAIN_LOOKS)}, got {self.look!r}")
        if self.scenes < 1 or self.test_scenes < 0 or self.image_size < 32:
            raise ConfigError(f"--scenes must be >= 1, --test_scenes >= 0 and --image_size >= 32, got {self.scenes}, "
                              f"{self.test_scenes}, {self.image_size}")

    def n_test_scenes(self) -> int:
        """Scenes per task in each test split."""
        return self.test_scenes or max(2, self.scenes // 4)


def cmd_data_pointing(cfg: PointingDataConfig) -> int:
    """``hiwe data pointing``: write every split; prints where."""
    from hiwe.perception.lite.data import build_pointing_dataset

    out = build_pointing_dataset(cfg.output_dir, scenes_per_task=cfg.scenes, image_size=cfg.image_size,
                                 version=cfg.version, test_scenes_per_task=cfg.n_test_scenes(), look=cfg.look)
    print(f"pointing dataset written to {out}")
    return 0


def cmd_train_pointer(cfg) -> int:
    """``hiwe train pointer``: train (or resume), then print the per-split report."""
    from hiwe.perception.lite.train import train_pointer

    command = "hiwe " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train"] else ""
    report = train_pointer(cfg, command=command)
    for name, s in report["splits"].items():
        rel = "-" if s["relevance_accuracy"] is None else f"{s['relevance_accuracy']:.3f}"
        print(f"{name:16s} {s['samples']:5d} samples  point accuracy {s['point_accuracy']:.3f}  relevance {rel}")
    print(f"checkpoint: {cfg.output_dir}/pointer.pt; report: {cfg.output_dir}/report.md, loss.png")
    return 0

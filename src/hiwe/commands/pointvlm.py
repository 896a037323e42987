"""``hiwe data build-mixture`` (a PointVLM training mixture from a recipe) and ``hiwe train pointvlm`` (fine-tuning
a Qwen-VL checkpoint on it)."""

from __future__ import annotations

import dataclasses
import shlex
import sys
from dataclasses import dataclass
from typing import Literal

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class BuildMixtureConfig:
    """Build a PointVLM training mixture: sharded JSONL and a manifest, from a recipe."""

    recipe: str = "paper"
    """a named recipe (paper, mini, and Table 3's no_vqa, no_lvis, no_pixel, no_sim, no_robo) or a YAML file"""
    data_root: str = "data"
    """replaces ${data_root} in the recipe's paths"""
    output_dir: str = "outputs/mixture"
    """where the shards and manifest.json go"""
    family: Literal["", "qwen2_vl", "qwen2_5_vl", "qwen3_vl"] = ""
    """the model family whose coordinate convention the answers use ('' = the recipe's target)"""
    min_pixels: int = 0
    """image processor lower bound, pixels (0 = the recipe's); Qwen2.5-VL answers depend on it"""
    max_pixels: int = 0
    """image processor upper bound, pixels (0 = the recipe's); must match training and inference"""
    seed: int = -1
    """draw seed (-1 = the recipe's)"""

    def __post_init__(self) -> None:
        if self.min_pixels < 0 or self.max_pixels < 0:
            raise ConfigError("--min_pixels and --max_pixels must be >= 0")


def cmd_build_mixture(cfg: BuildMixtureConfig) -> int:
    """``hiwe data build-mixture``: build, then print the per-source counts and skip reports."""
    from hiwe.pointvlm.mixture import build_mixture, load_recipe

    recipe = load_recipe(cfg.recipe, cfg.data_root)
    target = recipe.target
    changes = {k: v for k, v in (("family", cfg.family), ("min_pixels", cfg.min_pixels),
                                 ("max_pixels", cfg.max_pixels)) if v}
    if changes:
        recipe = dataclasses.replace(recipe, target=dataclasses.replace(target, **changes))
    if cfg.seed >= 0:
        recipe = dataclasses.replace(recipe, seed=cfg.seed)
    command = "hiwe " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["data"] else ""
    manifest = build_mixture(recipe, cfg.output_dir, command=command, progress=True)
    for name, s in manifest["sources"].items():
        skipped = {k: v for k, v in s["report"]["counts"].items() if k != "kept"}
        print(f"{name:10s} {s['reader']:11s} requested {s['requested']!s:>8}  available {s['available']:8d}  "
              f"written {s['written']:8d}  upsampled {s['upsampled']:6d}  skipped {skipped or 'none'}")
    print(f"{manifest['total']} records in {len(manifest['shards'])} shard(s) for {recipe.target.family} "
          f"-> {cfg.output_dir}/manifest.json")
    return 0


def cmd_train_pointvlm(cfg) -> int:
    """``hiwe train pointvlm``: train (or resume), then print where the model is."""
    from hiwe.pointvlm.sft import train_pointvlm

    command = "hiwe " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train"] else ""
    report = train_pointvlm(cfg, command=command)
    print(f"steps {report['steps']}/{report['of']}, loss {report['loss_first']} -> {report['loss_last']}, "
          f"{report['wall_s']} s")
    if "eval" in report:
        print(f"eval point accuracy {report['eval']['point_accuracy']:.3f} on {report['eval']['samples']} records")
    if "model_dir" in report:
        print(f"model: {report['model_dir']} (--pointer.backend qwen --pointer.qwen.model {report['model_dir']})")
    else:
        print(f"stopped before the end; run the same command again to resume from {cfg.output_dir}/checkpoint-last")
    return 0

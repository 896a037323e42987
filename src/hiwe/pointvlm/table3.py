"""``hiwe train data-composition``: the paper's Table 3 (data-composition ablation) as one command sequence.

For each recipe (``paper`` = "All", and the five ablations ``no_vqa``, ``no_lvis``, ``no_pixel``, ``no_sim``,
``no_robo``), three steps, each a plain ``hiwe`` command run in a subprocess and skipped when its output is
already there (so a stopped sequence resumes where it stopped):

1. ``hiwe data build-mixture --recipe R --data_root D --family F --output_dir OUT/R/mixture``
2. ``hiwe train pointvlm --model BASE --data OUT/R/mixture --output_dir OUT/R/train [train options]``
3. ``hiwe point-eval --pointer.backend qwen --pointer.qwen.model OUT/R/train/model --dataset roborefit --path RR
   --split test --runs 3 --output_dir OUT/R/eval``

Then ``OUT/table3.md``: RoboRefIt point accuracy (mean ± std over the runs) per recipe beside the paper's figures.
``--dry_run`` prints the commands only. It needs GPUs for a real base model (docs/training.md gives the memory and
time); on the CPU it runs end to end only with a tiny model (the tests do that).
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from hiwe.errors import ConfigError

#: Table 3 of the paper: RoboRefIt point accuracy, % (mean ± std)
PAPER = {"no_vqa": "42.5 ± 3.7", "no_lvis": "25.8 ± 2.1", "no_pixel": "32.6 ± 5.3", "no_sim": "46.6 ± 3.2",
         "no_robo": "47.8 ± 3.3", "paper": "52.1 ± 1.2"}
COLUMNS = {"no_vqa": "No VQA", "no_lvis": "No LVIS", "no_pixel": "No Pixel", "no_sim": "No Sim", "no_robo": "No Robo",
           "paper": "All"}


@dataclass(frozen=True)
class DataCompositionConfig:
    """Table 3: build, train and evaluate each recipe of the data-composition ablation."""

    model: str = ""
    """the base checkpoint directory (the paper: Qwen2-VL-7B-Instruct)"""
    data_root: str = "data"
    """where the sources lie (the recipes' ${data_root})"""
    roborefit: str = ""
    """the RoboRefIt dataset directory (evaluation on testA + testB)"""
    output_dir: str = "outputs/table3"
    """one directory per recipe, and table3.md"""
    family: str = "qwen2_vl"
    """the model family the mixtures are rendered for (must be the base model's)"""
    recipes: tuple[str, ...] = ("no_vqa", "no_lvis", "no_pixel", "no_sim", "no_robo", "paper")
    """recipes to run (named or YAML files)"""
    train_args: str = ""
    """more hiwe train pointvlm options, e.g. '--tuning full --epochs 1'"""
    runs: int = 3
    """point-eval runs"""
    dry_run: bool = False
    """print the commands, run nothing"""

    def __post_init__(self) -> None:
        if not self.dry_run and (not self.model or not self.roborefit):
            raise ConfigError("--model (the base checkpoint) and --roborefit (the evaluation set) are required")


def _key(recipe: str) -> str:
    return Path(recipe).stem if recipe.endswith((".yaml", ".yml")) else recipe


def steps(cfg: DataCompositionConfig) -> list[tuple[str, list[str], Path]]:
    """(recipe, command arguments after ``hiwe``, the file whose presence means the step is done), in order."""
    out, seq = Path(cfg.output_dir), []
    for recipe in cfg.recipes:
        d = out / _key(recipe)
        seq.append((recipe, ["data", "build-mixture", "--recipe", recipe, "--data_root", cfg.data_root, "--family",
                             cfg.family, "--output_dir", str(d / "mixture")], d / "mixture" / "manifest.json"))
        seq.append((recipe, ["train", "pointvlm", "--model", cfg.model or "BASE_MODEL", "--data", str(d / "mixture"),
                             "--output_dir", str(d / "train"), *shlex.split(cfg.train_args)],
                    d / "train" / "model" / "config.json"))
        seq.append((recipe, ["point-eval", "--pointer.backend", "qwen", "--pointer.qwen.model",
                             str(d / "train" / "model"), "--dataset", "roborefit", "--path",
                             cfg.roborefit or "ROBOREFIT", "--split", "test", "--runs", str(cfg.runs),
                             "--ceiling", "False", "--floor", "False", "--output_dir", str(d / "eval")],
                    d / "eval" / "point_eval" / "roborefit_qwen.json"))
    return seq


def table(cfg: DataCompositionConfig) -> str:
    """Table 3 from the finished evaluations (``-`` where a recipe has none yet), beside the paper's."""
    cells = {}
    for recipe in cfg.recipes:
        file = Path(cfg.output_dir) / _key(recipe) / "eval" / "point_eval" / "roborefit_qwen.json"
        if file.is_file():
            summary = json.loads(file.read_text())["summary"]
            st = next(iter(summary.values()))["all"]
            cells[_key(recipe)] = f"{st['mean']:.1f} ± {st['std']:.1f}"
    keys = [_key(r) for r in cfg.recipes]
    head = "| | " + " | ".join(COLUMNS.get(k, k) for k in keys) + " |"
    return "\n".join([head, "|---" * (len(keys) + 1) + "|",
                      "| this run | " + " | ".join(cells.get(k, "-") for k in keys) + " |",
                      "| paper | " + " | ".join(PAPER.get(k, "-") for k in keys) + " |"]) + "\n"


def cmd_data_composition(cfg: DataCompositionConfig) -> int:
    """Run (or print) the sequence, then write ``table3.md``; exit code of the first failing step."""
    for recipe, args, done in steps(cfg):
        line = "hiwe " + " ".join(shlex.quote(a) for a in args)
        if cfg.dry_run:
            print(line)
            continue
        if done.is_file():
            print(f"[{recipe}] done already: {line}")
            continue
        print(f"[{recipe}] {line}", flush=True)
        rc = subprocess.run([sys.executable, "-m", "hiwe.cli", *args]).returncode
        if rc != 0:
            print(f"[{recipe}] failed with exit code {rc}; fix it and run the same command again to resume")
            return rc
    if not cfg.dry_run:
        text = table(cfg)
        Path(cfg.output_dir, "table3.md").write_text(text)
        print(text)
    return 0

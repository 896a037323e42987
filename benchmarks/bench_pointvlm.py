"""PointVLM training's code path on this CPU: mixture build rate and fine-tuning step time of the tiny models.

    python benchmarks/bench_pointvlm.py --data outputs/pointing_data/test_seeds --records 512 --steps 20 \\
        --write BENCHMARKS.md

Builds a mixture of ``--records`` records of a ``hiwe data pointing`` split (the ``hiwe`` reader: image verify,
mask decode, points inside each mask) for each family, then trains the tiny randomly initialised Qwen2-VL and
Qwen2.5-VL models (hidden 64, 2 layers, the real 151,669-token tokenizer; ``hiwe.perception.tiny``) for
``--steps`` optimizer steps of batch 8, full fine-tuning and LoRA, with and without gradient checkpointing, and
reports the wall time per step (the whole call: data encoding, the steps, the checkpoint and the model export)
and the loss before and after. These are the
code path's costs, not pointing quality: the models are random. Writes section ``pointvlm`` of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.perception.tiny import save_tiny_qwen  # noqa: E402
from hiwe.pointvlm.mixture import build_mixture, parse_recipe  # noqa: E402
from hiwe.pointvlm.sft import TrainPointVLMConfig, train_pointvlm  # noqa: E402

FAMILIES = ("qwen2_vl", "qwen2_5_vl")
PIXELS = {"min_pixels": 112 * 112, "max_pixels": 112 * 112}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="a hiwe data pointing split directory")
    ap.add_argument("--records", type=int, default=512)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--write", default="")
    args = ap.parse_args()
    rows, builds = [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for family in FAMILIES:
            recipe = parse_recipe({"name": "bench", "target": {"family": family, **PIXELS}, "sources": [
                {"name": "sim", "reader": "hiwe", "path": args.data, "count": args.records}]})
            t0 = time.perf_counter()
            manifest = build_mixture(recipe, root / f"mix_{family}")
            dt = time.perf_counter() - t0
            available = manifest["sources"]["sim"]["available"]
            builds.append(f"| {family} | {available} | {manifest['total']} | {dt:.1f} | {available / dt:.0f} |")
            model = save_tiny_qwen(family, root / f"tiny_{family}", max_pixels=PIXELS["max_pixels"])
            for tuning in ("full", "lora"):
                for ckpt in (False, True):
                    out = root / f"run_{family}_{tuning}_{ckpt}"
                    cfg = TrainPointVLMConfig(model=str(model), data=str(root / f"mix_{family}"), output_dir=str(out),
                                              tuning=tuning, lr=1e-3, projector_lr=1e-3, batch=8, grad_accum=1,
                                              max_steps=args.steps, gradient_checkpointing=ckpt, progress=False,
                                              save_every=10_000, lora_r=16, lora_alpha=32)
                    t0 = time.perf_counter()
                    report = train_pointvlm(cfg)
                    wall = time.perf_counter() - t0
                    rows.append(f"| {family} | {tuning} | {'on' if ckpt else 'off'} | {wall / args.steps:.2f} | "
                                f"{report['loss_first']:.2f} -> {report['loss_last']:.2f} |")
    body = "\n".join([
        f"## PointVLM training code path (tiny random models, CPU) — commit {git_rev()}",
        "",
        f"Machine: {machine()}. Command: `python benchmarks/bench_pointvlm.py --data {args.data} --records "
        f"{args.records} --steps {args.steps}`. Tiny randomly initialised models (hidden 64, 2 layers, real Qwen "
        "tokenizer, 19.6 M parameters): the cost of the code path, not pointing quality.",
        "",
        "Mixture build (`hiwe` reader: every record of the split read, image verified, masks decoded, points drawn; "
        "then the draw rendered and written):",
        "",
        "| family | records read | written | seconds | records read / s |",
        "|---|---|---|---|---|",
        *builds,
        "",
        f"Fine-tuning, batch 8, images at {PIXELS['max_pixels']} pixels (16 image tokens), {args.steps} steps "
        "(wall time per step includes the first steps, data encoding, checkpoint and model export):",
        "",
        "| family | tuning | gradient checkpointing | s / step | loss first -> last |",
        "|---|---|---|---|---|",
        *rows,
    ])
    print(body)
    if args.write:
        write_section(args.write, "pointvlm", body)


if __name__ == "__main__":
    main()

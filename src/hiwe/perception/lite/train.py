"""Training the lite pointer (:mod:`hiwe.perception.lite.model`) on a generated pointing dataset, on a CPU.

``train_pointer(config)`` reads the ``train`` split (and a validation split) written by
:func:`hiwe.perception.lite.data.build_pointing_dataset` (or any directory in that format, e.g. converted real
images), trains with a fixed seed, validates every ``val_every`` steps, and writes into ``output_dir``:

- ``last.pt`` (weights, optimizer, step, generator states, history: resumed from when present) and ``pointer.pt``
  (the best validation accuracy so far, in the checkpoint format :func:`~hiwe.perception.lite.pointer.load_checkpoint`
  reads, with how it was made);
- ``history.jsonl`` (loss per logged step, validation accuracy), ``loss.png`` (the curves) and ``report.json`` /
  ``report.md`` (per-split point accuracy and relevance accuracy of the final ``pointer.pt``).

Losses: relevance (multi-label BCE over the vocabulary, task samples only: a referring question names its object
with its expression; plus off-task instructions, :data:`NEGATIVE_INSTRUCTIONS`, that ask for nothing) plus, per
(image, object), BCE of the heatmap against the object's cell coverage and a spatial cross-entropy of its softmax
against the coverage normalised to a distribution. Point accuracy = the fraction of answered points inside the
object's mask; an object the answer misses counts its points as wrong.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError

#: Instructions that name no object of the task scenes: trained to ask for nothing, so that such an instruction gets
#: a typed pointing error instead of invented points (the tests ask others).
NEGATIVE_INSTRUCTIONS = (
    "tell me a joke", "what time is it", "sing a song", "turn around and wave", "say hello to everyone",
    "how is the weather today", "count to ten", "write an email to my boss", "play some music",
    "book a table for two", "translate this sentence", "what is the capital of france", "stand still",
    "call my mother", "order a pizza", "dance for me", "set an alarm for seven", "describe your day",
    "switch to spanish", "read me the news",
)

#: splits a dataset directory may hold, in report order (``train`` is read for training only)
EVAL_SPLITS = ("test_seeds", "test_phrasing", "test_combo", "test_appearance")


@dataclass(frozen=True)
class TrainPointerConfig:
    """``hiwe train pointer``: the lite pointer's training run."""

    data: str = "outputs/pointing_data"
    """dataset directory (holding train/ and the test_* splits), or one split directory (train on it)"""
    output_dir: str = "outputs/lite_pointer"
    """where checkpoints, history, plots and the report go"""
    steps: int = 3000
    """optimizer steps"""
    batch: int = 32
    """samples per step"""
    lr: float = 2e-3
    """AdamW learning rate (cosine decay to 5 % over the run)"""
    weight_decay: float = 1e-4
    """AdamW weight decay"""
    image_size: int = 128
    """network input size, pixels (a multiple of 8)"""
    width: int = 32
    """channels of the network's first stage"""
    val_every: int = 250
    """steps between validations and checkpoints"""
    val_samples: int = 300
    """validation samples (from test_seeds, else 10 % of train)"""
    seed: int = 0
    """seed of the initialisation, batching and augmentation"""
    threads: int = 0
    """torch CPU threads (0: all cores)"""
    resume: bool = True
    """continue from output_dir/last.pt when it is there"""
    progress: bool = True
    """show a progress bar"""
    max_samples: int = 0
    """use at most this many training samples (0: all)"""
    n_points: int = 5
    """points answered per object when scoring"""

    def __post_init__(self) -> None:
        for name in ("steps", "batch", "val_every", "val_samples", "image_size", "width"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if self.image_size % 8:
            raise ConfigError(f"--image_size must be a multiple of 8, got {self.image_size}")
        if not self.lr > 0 or self.weight_decay < 0 or self.seed < 0 or self.threads < 0 or self.max_samples < 0:
            raise ConfigError("--lr must be > 0; --weight_decay, --seed, --threads, --max_samples >= 0")


@dataclass
class _Item:
    """One training example, preprocessed: image (3, S, S) uint8, instruction, per object (name, coverage, mask)."""

    image: np.ndarray
    instruction: str
    names: list[str]
    coverage: list[np.ndarray]
    masks: list[np.ndarray]
    relevance: bool
    tags: dict = field(default_factory=dict)
    category: str = ""


def _items(samples: list, image_size: int) -> list[_Item]:
    import torch
    import torch.nn.functional as F

    from hiwe.perception.lite.model import mask_target
    from hiwe.perception.lite.pointer import refer_expression

    grid = image_size // 8
    out = []
    for s in samples:
        img = torch.from_numpy(np.array(s.image)).permute(2, 0, 1)[None].float()
        img = F.interpolate(img, size=(image_size, image_size), mode="bilinear", align_corners=False)[0]
        expression = refer_expression(s.instruction) if s.kind == "refer" else None
        names = [expression] if expression is not None else list(s.targets)
        masks = list(s.targets.values())[: len(names)]
        out.append(_Item(img.round().clamp(0, 255).to(torch.uint8).numpy(), s.instruction, names,
                         [mask_target(m, grid).numpy() for m in masks], [np.asarray(m, bool) for m in masks],
                         relevance=expression is None, tags=dict(s.tags), category=s.category))
    return out


def _split_dirs(data: Path) -> tuple[Path, dict[str, Path]]:
    """(the training directory, split name -> evaluation directory)."""
    if (data / "manifest.json").is_file():
        return data, {}
    train = data / "train"
    if not (train / "manifest.json").is_file():
        raise ConfigError(f"{data}: no dataset here (neither {data}/manifest.json nor {train}/manifest.json); "
                          f"make one with hiwe data pointing --output_dir {data}")
    return train, {s: data / s for s in EVAL_SPLITS if (data / s / "manifest.json").is_file()}


def _batch(net, items: list[_Item], rng: np.random.Generator, *, augment: bool):
    """Loss of one batch: (total, relevance part, heatmap part) tensors."""
    import torch
    import torch.nn.functional as F

    imgs = torch.from_numpy(np.stack([it.image for it in items])).float() / 255.0
    if augment:  # brightness / contrast jitter and pixel noise (what a real camera varies)
        b = len(items)
        gain = torch.from_numpy(rng.uniform(0.8, 1.2, (b, 1, 1, 1))).float()
        bias = torch.from_numpy(rng.uniform(-0.08, 0.08, (b, 1, 1, 1))).float()
        imgs = (imgs * gain + bias + torch.randn(imgs.shape) * 0.02).clamp(0, 1)
    feats = net.encode_image(imgs)
    rows, instr, names, cover = [], [], [], []
    for i, it in enumerate(items):
        for n, c in zip(it.names, it.coverage):
            rows.append(i)
            instr.append(it.instruction)
            names.append(n)
            cover.append(c)
    logits = net.heatmaps(feats[rows], instr, names)
    target = torch.from_numpy(np.stack(cover)).float()
    bce = F.binary_cross_entropy_with_logits(logits, target, pos_weight=torch.tensor(4.0))
    dist = target.flatten(1) / target.flatten(1).sum(dim=1, keepdim=True).clamp_min(1e-6)
    spatial = -(dist * F.log_softmax(logits.flatten(1), dim=1)).sum(dim=1).mean()
    heat = bce + 0.2 * spatial
    rel_items = [it for it in items if it.relevance]
    negatives = [NEGATIVE_INSTRUCTIONS[int(i)] for i in rng.integers(0, len(NEGATIVE_INSTRUCTIONS),
                                                                        max(1, len(items) // 8))]
    index = {n: k for k, n in enumerate(net.vocab)}
    y = torch.zeros(len(rel_items) + len(negatives), len(net.vocab))  # negatives ask for nothing
    for r, it in enumerate(rel_items):
        for n in it.names:
            if n in index:
                y[r, index[n]] = 1.0
    texts = [it.instruction for it in rel_items] + negatives
    rel = F.binary_cross_entropy_with_logits(net.relevance_logits(texts), y)
    return heat + rel, rel, heat


def evaluate(net, items: list[_Item], n_points: int = 5, threshold: float = 0.5) -> dict:
    """Scores of ``net`` on preprocessed ``items``: ``point_accuracy`` (answered points inside their object's mask,
    missed objects counting as wrong), ``relevance_accuracy`` (task samples whose asked-for set is exactly the
    targets), per category, and the number of samples."""
    import torch

    from hiwe.perception.lite.pointer import heatmap_probs, region_points, relevance_probs

    net.eval()
    good = total = rel_ok = rel_n = 0
    per_cat: dict[str, list[int]] = {}
    with torch.no_grad():
        for it in items:
            h, w = it.masks[0].shape
            names = it.names
            if it.relevance:
                asked = {n for n, v in zip(net.vocab, relevance_probs(net, it.instruction)) if v >= threshold}
                rel_ok += asked == set(it.names)
                rel_n += 1
                names = [n for n in it.names if n in asked]
            image = torch.from_numpy(it.image[None]).float() / 255.0
            probs = heatmap_probs(net, image, it.instruction, it.names, (h, w))
            g = 0
            for n, prob, mask in zip(it.names, probs, it.masks):
                if n not in names:
                    continue
                pts = region_points(prob, n_points)
                if len(pts):
                    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
                    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
                    g += int(mask[v, u].sum())
            t = n_points * len(it.names)
            good, total = good + g, total + t
            c = per_cat.setdefault(it.category, [0, 0])
            c[0], c[1] = c[0] + g, c[1] + t
    net.train()
    return {"point_accuracy": good / max(total, 1), "relevance_accuracy": rel_ok / rel_n if rel_n else None,
            "samples": len(items), "per_category": {k: v[0] / max(v[1], 1) for k, v in sorted(per_cat.items())}}


def _plot(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [h["step"] for h in history if "loss" in h]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    for key in ("loss", "heat", "relevance"):
        ax[0].plot(steps, [h[key] for h in history if "loss" in h], label=key)
    ax[0].set_xlabel("step"), ax[0].set_ylabel("training loss"), ax[0].set_yscale("log"), ax[0].legend()
    val = [h for h in history if "val_point_accuracy" in h]
    ax[1].plot([h["step"] for h in val], [h["val_point_accuracy"] for h in val], marker="o", label="points")
    ax[1].plot([h["step"] for h in val], [h["val_relevance_accuracy"] or 0 for h in val], marker="s",
               label="relevance")
    ax[1].set_xlabel("step"), ax[1].set_ylabel("validation accuracy"), ax[1].set_ylim(0, 1), ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train_pointer(cfg: TrainPointerConfig, *, command: str = "") -> dict:
    """Train (or resume) the lite pointer as ``cfg`` says; returns the final report (also written to disk).

    Raises:
        ConfigError: no dataset at ``cfg.data``, an empty training split, or a ``last.pt`` from other settings.
    """
    import torch
    from tqdm import tqdm

    from hiwe.perception.lite.model import LiteNetConfig, LitePointNet
    from hiwe.perception.lite.pointer import load_checkpoint, save_checkpoint
    from hiwe.perception.lite.samples import read_dataset, read_manifest

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    train_dir, eval_dirs = _split_dirs(Path(cfg.data))  # before anything is written
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(train_dir)
    samples = read_dataset(train_dir)
    if cfg.max_samples:
        samples = samples[: cfg.max_samples]
    if not samples:
        raise ConfigError(f"{train_dir}: the training split holds no usable sample")
    t0 = time.perf_counter()
    items = _items(samples, cfg.image_size)
    rng = np.random.default_rng(cfg.seed)
    if "test_seeds" in eval_dirs:
        val_items = _items(read_dataset(eval_dirs["test_seeds"])[: cfg.val_samples], cfg.image_size)
    else:  # hold out 10 % of train
        order = rng.permutation(len(items))
        k = max(1, min(cfg.val_samples, len(items) // 10))
        val_items = [items[i] for i in order[:k]]
        items = [items[i] for i in order[k:]]
    vocab = sorted({n for it in items if it.relevance for n in it.names})
    torch.manual_seed(cfg.seed)
    net = LitePointNet(vocab, LiteNetConfig(image_size=cfg.image_size, width=cfg.width))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps)))
    made_by = {"command": command, "data": str(Path(cfg.data)), "data_version": manifest.get("data_version"),
               "data_sha256": manifest.get("sha256"), "config": asdict(cfg), "train_samples": len(items)}
    history: list[dict] = []
    step, best = 0, -1.0
    last = out / "last.pt"
    if cfg.resume and last.is_file():
        blob = torch.load(last, map_location="cpu", weights_only=False)
        if blob.get("vocab") != vocab or blob.get("made_by", {}).get("data_sha256") != manifest.get("sha256"):
            raise ConfigError(f"{last} was trained on other data or another vocabulary; use another --output_dir "
                              f"or --resume False")
        net.load_state_dict(blob["state_dict"])
        opt.load_state_dict(blob["optimizer"])
        sched.load_state_dict(blob["scheduler"])
        step, best, history = int(blob["step"]), float(blob["best"]), list(blob["history"])
        rng = np.random.default_rng()
        rng.bit_generator.state = blob["rng"]
        torch.set_rng_state(blob["torch_rng"])
    net.train()
    bar = tqdm(total=cfg.steps, initial=step, desc="train pointer", disable=not cfg.progress, unit="step")
    while step < cfg.steps:
        batch = [items[i] for i in rng.integers(0, len(items), cfg.batch)]
        loss, rel, heat = _batch(net, batch, rng, augment=True)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        bar.update(1)
        if step % 10 == 0 or step == 1:
            history.append({"step": step, "loss": float(loss.detach()), "relevance": float(rel.detach()),
                            "heat": float(heat.detach()),
                            "lr": float(sched.get_last_lr()[0])})
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
        if step % cfg.val_every == 0 or step == cfg.steps:
            score = evaluate(net, val_items, cfg.n_points)
            history.append({"step": step, "val_point_accuracy": score["point_accuracy"],
                            "val_relevance_accuracy": score["relevance_accuracy"]})
            bar.write(f"step {step}: validation point accuracy {score['point_accuracy']:.3f}, relevance "
                      f"{score['relevance_accuracy']}")
            if score["point_accuracy"] > best:
                best = score["point_accuracy"]
                save_checkpoint(out / "pointer.pt", net, made_by=made_by | {"step": step, "val": score})
            save_checkpoint(last, net, made_by=made_by, extra={
                "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "step": step, "best": best,
                "history": history, "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()})
            with open(out / "history.jsonl", "w") as f:
                f.writelines(json.dumps(h) + "\n" for h in history)
    bar.close()
    _plot(history, out / "loss.png")
    final, _ = load_checkpoint(out / "pointer.pt")
    report = {"train_wall_s": round(time.perf_counter() - t0, 1), "steps": step, "vocab": vocab,
              "made_by": made_by, "splits": {"validation": evaluate(final, val_items, cfg.n_points)}}
    for name, d in eval_dirs.items():
        report["splits"][name] = evaluate(final, _items(read_dataset(d), cfg.image_size), cfg.n_points)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    lines = ["| split | samples | point accuracy | relevance accuracy |", "|---|---|---|---|"]
    for name, s in report["splits"].items():
        rel = "-" if s["relevance_accuracy"] is None else f"{s['relevance_accuracy']:.3f}"
        lines.append(f"| {name} | {s['samples']} | {s['point_accuracy']:.3f} | {rel} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return report

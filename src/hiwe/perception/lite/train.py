"""Training the lite pointer (:mod:`hiwe.perception.lite.model`) on a generated pointing dataset, on a CPU.

``train_pointer(config)`` reads the ``train`` split (and a validation split) written by
:func:`hiwe.perception.lite.data.build_pointing_dataset` (or any directory in that format, e.g. converted real
images), trains with a fixed seed, validates every ``val_every`` steps, and writes into ``output_dir``:

- ``last.pt`` (weights, optimizer, step, generator states, history: resumed from when present) and ``pointer.pt``
  (the best validation accuracy so far, in the checkpoint format :func:`~hiwe.perception.lite.pointer.load_checkpoint`
  reads, with how it was made);
- ``history.jsonl`` (loss per logged step, validation accuracy), ``loss.png`` (the curves) and ``report.json`` /
  ``report.md`` (per-split point accuracy and relevance accuracy of the final ``pointer.pt``).

Losses: relevance (multi-label BCE summed over the vocabulary, on ``questions`` task instructions per step drawn
from all training task samples, text only: a referring question names its object with its expression; plus
off-task instructions, :data:`NEGATIVE_INSTRUCTIONS`, that ask for nothing) plus, per (image, object) of the batch,
BCE of the heatmap against the object's cell coverage and a spatial cross-entropy of its softmax against the
coverage normalised to a distribution. Training images are jittered (brightness, per-channel gain, gamma, offset,
noise) and shifted by up to ``max_shift`` heatmap cells; instruction words are dropped with ``word_dropout``; a
fraction ``absent`` of the task samples also asks another task's question about objects the scene lacks, whose
heatmaps must stay empty. Point accuracy = the fraction of answered points inside the object's mask; an object the
answer misses counts its points as wrong.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.lite.sources import NEGATIVE_INSTRUCTIONS


@dataclass(frozen=True)
class TrainPointerConfig:
    """``hiwe train pointer``: the lite pointer's training run."""

    data: str = "outputs/pointing_data"
    """dataset directory (holding train/ and the test_* splits), or one split directory (train on it); with
    --data_format roborefit, a RoboRefIt directory"""
    data_format: Literal["hiwe", "roborefit"] = "hiwe"
    """hiwe (hiwe data pointing's format) or roborefit (real images: its train split trains, testA / testB
    validate and are reported; a referring-only pointer, no task vocabulary)"""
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
    stride: int = 4
    """heatmap stride, pixels (4 or 8)"""
    text: Literal["hashed", "minilm+hashed"] = "hashed"
    """text encoder: hashed words and trigrams (trained from scratch), or those plus the frozen pretrained sentence
    embedding all-MiniLM-L6-v2 (shipped offline by the vlm extra; the shipped checkpoint's; docs/pointing.md)"""
    word_dropout: float = 0.2
    """probability of dropping each instruction word in training"""
    questions: int = 64
    """task instructions per step for the relevance loss (text only)"""
    max_shift: int = 2
    """largest random shift of a training image, heatmap cells per axis"""
    absent: float = 0.25
    """fraction of task samples that also get another task's question about objects their scene lacks (empty
    heatmaps)"""
    val_every: int = 250
    """steps between validations and checkpoints"""
    val_samples: int = 600
    """validation samples (drawn from test_seeds, else held out of train: at most 10 %)"""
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
    exclude_tasks: tuple[str, ...] = ()
    """leave these tasks' scenes out of training and validation (leave-one-task-out: the task's own test figures
    are then zero-shot)"""
    n_points: int = 5
    """points answered per object when scoring"""

    def __post_init__(self) -> None:
        for name in ("steps", "batch", "val_every", "val_samples", "image_size", "width", "questions"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if self.image_size % 8:
            raise ConfigError(f"--image_size must be a multiple of 8, got {self.image_size}")
        if self.stride not in (4, 8) or not 0 <= self.word_dropout < 1:
            raise ConfigError(f"--stride must be 4 or 8, --word_dropout in [0, 1): {self.stride}, {self.word_dropout}")
        if (not self.lr > 0 or self.weight_decay < 0 or self.seed < 0 or self.threads < 0 or self.max_samples < 0
                or self.max_shift < 0 or not 0 <= self.absent <= 1):
            raise ConfigError("--lr must be > 0; --weight_decay, --seed, --threads, --max_samples, --max_shift >= 0; "
                              "--absent in [0, 1]")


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
    task: str = ""


def sample_task(sample) -> str:
    """The task whose scene a generated sample shows (the first word of its ``source``)."""
    return sample.source.split(" ", 1)[0]


def _items(samples: list, image_size: int, stride: int) -> list[_Item]:
    import torch
    import torch.nn.functional as F

    from hiwe.perception.lite.model import mask_target
    from hiwe.perception.lite.pointer import refer_expression

    grid = image_size // stride
    out = []
    for s in samples:
        img = torch.from_numpy(np.array(s.image)).permute(2, 0, 1)[None].float()
        img = F.interpolate(img, size=(image_size, image_size), mode="bilinear", align_corners=False)[0]
        expression = refer_expression(s.instruction) if s.kind == "refer" else None
        names = [expression] if expression is not None else list(s.targets)
        masks = list(s.targets.values())[: len(names)]
        out.append(_Item(img.round().clamp(0, 255).to(torch.uint8).numpy(), s.instruction, names,
                         [mask_target(m, grid).numpy() for m in masks], [np.asarray(m, bool) for m in masks],
                         relevance=expression is None, tags=dict(s.tags), category=s.category,
                         task=sample_task(s)))
    return out


def _names_by_task(questions) -> dict[str, set[str]]:  # task -> every answer name of its (instruction, names, task)
    return {t: set().union(*(a for _, a, u in questions if u == t)) for t in {q[2] for q in questions}}


def _batch(net, items: list[_Item], rng: np.random.Generator, *, augment: bool, word_dropout: float = 0.0,
           questions: list[tuple[str, tuple[str, ...], str]] = (), n_questions: int = 0, max_shift: int = 0,
           absent: float = 0.0, task_names: dict[str, set[str]] | None = None):
    """Loss of one batch: (total, relevance part, heatmap part) tensors.

    The heatmap part is over ``items``, plus, for a fraction ``absent`` of its task items, another task's question
    whose objects that scene does not hold (its heatmaps trained to stay empty: an absent object is then reported
    as not in view instead of pointed at). The relevance part is over ``n_questions`` task instructions drawn from
    ``questions`` ((instruction, answer names, task) triples; text only, so cheap) plus an eighth as many
    :data:`NEGATIVE_INSTRUCTIONS`, which ask for nothing (the batch's own task items when ``questions`` is
    empty)."""
    import torch
    import torch.nn.functional as F

    from hiwe.perception.lite.augment import augment
    from hiwe.perception.lite.model import select_features

    imgs = torch.from_numpy(np.stack([it.image for it in items])).float() / 255.0
    rows, instr, names, cover = [], [], [], []
    task_names = _names_by_task(questions) if task_names is None else task_names
    for i, it in enumerate(items):
        for n, c in zip(it.names, it.coverage):
            rows.append(i)
            instr.append(it.instruction)
            names.append(n)
            cover.append(c)
        if it.relevance and questions and rng.random() < absent:
            here = task_names.get(it.task, set(it.names))
            other = [q for q in (questions[int(k)] for k in rng.integers(0, len(questions), 8))
                     if q[2] != it.task and not set(q[1]) & here]
            if other:
                for n in other[0][1]:
                    rows.append(i)
                    instr.append(other[0][0])
                    names.append(n)
                    cover.append(np.zeros_like(it.coverage[0]))
    if augment:
        imgs, cover = augment(imgs, cover, rows, rng, net.config.stride, max_shift)
    feats = net.encode_image(imgs)
    logits = net.heatmaps(select_features(feats, rows), instr, names, word_dropout)
    target = torch.from_numpy(np.stack(cover)).float()
    bce = F.binary_cross_entropy_with_logits(logits, target, pos_weight=torch.tensor(4.0))
    dist = target.flatten(1) / target.flatten(1).sum(dim=1, keepdim=True).clamp_min(1e-6)
    spatial = -(dist * F.log_softmax(logits.flatten(1), dim=1)).sum(dim=1).mean()
    heat = bce + 0.2 * spatial
    if questions:
        asked = [questions[int(i)][:2] for i in rng.integers(0, len(questions), max(1, n_questions))]
    else:
        asked = [(it.instruction, tuple(it.names)) for it in items if it.relevance]
    negatives = [NEGATIVE_INSTRUCTIONS[int(i)] for i in rng.integers(0, len(NEGATIVE_INSTRUCTIONS),
                                                                        max(1, len(asked) // 8))]
    index = {n: k for k, n in enumerate(net.vocab)}
    y = torch.zeros(len(asked) + len(negatives), len(net.vocab))  # negatives ask for nothing
    for r, (_, answer) in enumerate(asked):
        for n in answer:
            if n in index:
                y[r, index[n]] = 1.0
    texts = [q for q, _ in asked] + negatives
    logit = net.relevance_logits(texts, word_dropout)  # summed over names: each name's error counts in full
    rel = F.binary_cross_entropy_with_logits(logit, y, reduction="sum") / len(texts)
    return heat + rel, rel, heat


def evaluate(net, items: list[_Item], n_points: int = 5, threshold: float = 0.5) -> dict:
    """Scores of ``net`` on preprocessed ``items``: ``point_accuracy`` (answered points inside their object's mask,
    missed objects counting as wrong), ``relevance_accuracy`` (task samples whose asked-for set is exactly the
    targets), per category, and the number of samples."""
    import torch

    from hiwe.perception.lite.pointer import heatmap_probs, region_points, relevance_probs

    was_training = net.training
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
    net.train(was_training)  # a pointer's network stays in eval mode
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
    for key, marker, label in (("val_point_accuracy", "o", "points"), ("val_relevance_accuracy", "s", "relevance")):
        ax[1].plot([h["step"] for h in val], [h[key] or 0 for h in val], marker=marker, label=label)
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

    from hiwe.perception.lite.model import LiteNetConfig, LitePointNet, training_words
    from hiwe.perception.lite.pointer import load_checkpoint, save_checkpoint
    from hiwe.perception.lite.samples import read_dataset, read_manifest
    from hiwe.perception.lite.sources import roborefit_sets, split_dirs

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    if cfg.data_format == "roborefit":  # before anything is written
        train_samples, eval_sets, manifest, val_split = roborefit_sets(cfg.data)
    else:
        train_dir, eval_dirs = split_dirs(Path(cfg.data))
        manifest = read_manifest(train_dir)
        train_samples = lambda: read_dataset(train_dir)  # noqa: E731
        eval_sets = {name: (lambda d=d: read_dataset(d)) for name, d in eval_dirs.items()}
        val_split = "test_seeds"
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    samples = [s for s in train_samples() if sample_task(s) not in cfg.exclude_tasks]
    if cfg.max_samples:
        samples = samples[: cfg.max_samples]
    if not samples:
        raise ConfigError(f"{cfg.data}: the training split holds no usable sample")
    t0 = time.perf_counter()
    items = _items(samples, cfg.image_size, cfg.stride)
    rng = np.random.default_rng(cfg.seed)
    if val_split in eval_sets:
        pool = [s for s in eval_sets[val_split]() if sample_task(s) not in cfg.exclude_tasks]
        pick = np.random.default_rng([cfg.seed, 1]).permutation(len(pool))[: cfg.val_samples]
        val_items = _items([pool[i] for i in sorted(pick)], cfg.image_size, cfg.stride)
    else:  # hold out 10 % of train
        order = rng.permutation(len(items))
        k = max(1, min(cfg.val_samples, len(items) // 10))
        val_items = [items[i] for i in order[:k]]
        items = [items[i] for i in order[k:]]
    vocab = sorted({n for it in items if it.relevance for n in it.names})
    questions = [(it.instruction, tuple(it.names), it.task) for it in items if it.relevance]
    by_task = _names_by_task(questions)  # once, not per step
    torch.manual_seed(cfg.seed)
    net = LitePointNet(vocab, LiteNetConfig(**{k: getattr(cfg, k) for k in ("image_size", "width", "stride", "text")}))
    net.text.known = training_words([it.instruction for it in items] + vocab + list(NEGATIVE_INSTRUCTIONS))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps)))
    made_by = {"command": command, "commands": [command], "data": str(Path(cfg.data)),
               "data_version": manifest.get("data_version"), "data_sha256": manifest.get("sha256"),
               "config": asdict(cfg), "train_samples": len(items)}
    history: list[dict] = []
    step, best, spent = 0, -1.0, 0.0  # spent: wall seconds of the earlier legs of a resumed run, up to last.pt
    last = out / "last.pt"
    if cfg.resume and last.is_file():
        blob = torch.load(last, map_location="cpu", weights_only=False)
        if blob.get("vocab") != vocab or blob.get("made_by", {}).get("data_sha256") != manifest.get("sha256"):
            raise ConfigError(f"{last} was trained on other data or another vocabulary; use another --output_dir "
                              f"or --resume False")
        before = blob.get("made_by", {})
        made_by["commands"] = [*before.get("commands", [before.get("command", "")]), command]  # every leg of the run
        net.load_state_dict(blob["state_dict"])
        opt.load_state_dict(blob["optimizer"])
        sched.load_state_dict(blob["scheduler"])
        step, best, history = int(blob["step"]), float(blob["best"]), list(blob["history"])
        spent = float(blob.get("wall_s", 0.0))
        rng = np.random.default_rng()
        rng.bit_generator.state = blob["rng"]
        torch.set_rng_state(blob["torch_rng"])
    net.train()
    bar = tqdm(total=cfg.steps, initial=step, desc="train pointer", disable=not cfg.progress, unit="step")
    while step < cfg.steps:
        batch = [items[i] for i in rng.integers(0, len(items), cfg.batch)]
        loss, rel, heat = _batch(net, batch, rng, augment=True, word_dropout=cfg.word_dropout, questions=questions,
                                 n_questions=cfg.questions, max_shift=cfg.max_shift, absent=cfg.absent,
                                 task_names=by_task)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        bar.update(1)
        if step % 10 == 0 or step == 1:
            history.append({"step": step, "loss": float(loss.detach()), "relevance": float(rel.detach()),
                            "heat": float(heat.detach()), "lr": float(sched.get_last_lr()[0])})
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
                "history": history, "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "wall_s": spent + time.perf_counter() - t0})
            with open(out / "history.jsonl", "w") as f:
                f.writelines(json.dumps(h) + "\n" for h in history)
    bar.close()
    _plot(history, out / "loss.png")
    final, leg = load_checkpoint(out / "pointer.pt")[0], time.perf_counter() - t0
    report = {"train_wall_s": round(spent + leg, 1), "leg_wall_s": round(leg, 1), "legs": len(made_by["commands"]),
              "steps": step, "vocab": vocab, "made_by": made_by,
              "splits": {"validation": evaluate(final, val_items, cfg.n_points)}}
    for name, load in eval_sets.items():
        report["splits"][name] = evaluate(final, _items(load(), cfg.image_size, cfg.stride), cfg.n_points)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    lines = ["| split | samples | point accuracy | relevance accuracy |", "|---|---|---|---|"]
    for name, s in report["splits"].items():
        rel = "-" if s["relevance_accuracy"] is None else f"{s['relevance_accuracy']:.3f}"
        lines.append(f"| {name} | {s['samples']} | {s['point_accuracy']:.3f} | {rel} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return report

"""``hiwe train bc``: the keyframe policy trained on recorded demonstrations (CPU; resumable; a fixed seed).

::

    hiwe train bc --data outputs/demos --output_dir outputs/bc --steps 3000
    hiwe train bc --data outputs/demos --tasks put_block --max_demos 10 --output_dir outputs/bc_put10

Each step draws ``batch`` samples (:mod:`hiwe.bc.data`) at random, moves each scene by a random rigid motion
(:func:`hiwe.bc.views.augment`), renders its views and trains on the sum of the heatmap cross-entropy (a Gaussian
around the next keyframe's projection in each view), the three Euler-angle classifications, the gripper's and the
linear-move classification. The demonstrations of each task are taken in seed order (``--max_demos``: the first
N). ``--val_demos`` demonstrations per task (the last in seed order) are held out; every ``eval_every`` steps the
policy is scored on their samples (position error, metres; rotation error, degrees; gripper accuracy).

Output in ``output_dir``: ``policy.pt`` (format version, network configuration, weights, the data it saw),
``checkpoint-last.pt`` (weights, optimiser, step, random state: ``--resume`` continues it), ``history.jsonl``,
``report.json`` and ``loss.png``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError

#: format version of policy.pt; the loader refuses others (2: the workspace cube of hiwe.bc.views grew to hold the
#: home TCP; a format-1 policy would decode its heatmaps into the wrong cube)
POLICY_FORMAT = 2
#: points kept per observation cloud (a seeded random subset)
CLOUD_POINTS = 16384


@dataclass(frozen=True)
class TrainBCConfig:
    """Train the keyframe behaviour-cloning policy on a demonstration store (hiwe collect)."""

    data: tuple[str, ...] = ("outputs/demos",)
    """demonstration stores (hiwe collect --output_dir)"""
    output_dir: str = "outputs/bc"
    """policy, checkpoints, history, report"""
    tasks: tuple[str, ...] = ()
    """train on these tasks only (empty: every task in the stores)"""
    max_demos: int = 0
    """demonstrations per task, the first in seed order (0: all but the held-out ones)"""
    val_demos: int = 0
    """demonstrations per task held out for validation (the last in seed order)"""
    steps: int = 3000
    """optimiser steps"""
    batch: int = 16
    """samples per step"""
    lr: float = 1e-3
    """AdamW learning rate (cosine decay, 5 % warm-up)"""
    res: int = 64
    """view resolution, pixels"""
    width: int = 128
    """transformer width"""
    layers: int = 4
    """transformer layers"""
    translate: float = 0.1
    """augmentation: scene translation per axis, +- metres"""
    yaw_deg: float = 45.0
    """augmentation: scene rotation about the vertical, +- degrees"""
    eval_every: int = 500
    """steps between validations"""
    save_every: int = 500
    """steps between checkpoints"""
    seed: int = 0
    """seed of initialisation, sampling and augmentation"""
    threads: int = 0
    """torch threads (0: all cores)"""
    resume: bool = True
    """continue output_dir/checkpoint-last.pt when it is there"""
    stop_after: int = 0
    """end this leg after this many steps (0: run to the end); the checkpoint is saved"""
    progress: bool = True
    """show a progress bar"""

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch < 1 or self.res % 8 or self.max_demos < 0 or self.val_demos < 0:
            raise ConfigError(f"--steps and --batch must be >= 1, --res a multiple of 8, --max_demos and --val_demos "
                              f">= 0; got {self.steps}, {self.batch}, {self.res}, {self.max_demos}, {self.val_demos}")


def select_demos(cfg: TrainBCConfig) -> tuple[list[Path], list[Path]]:
    """(training, validation) episode directories of the stores, per task in seed order.

    Raises:
        ConfigError: no demonstrations (of the asked tasks), or too few for the split.
    """
    from hiwe.demos.collect import stored_episodes

    by_task: dict[str, list[Path]] = {}
    for root in cfg.data:
        for d in stored_episodes(root):
            if not cfg.tasks or d.parent.name in cfg.tasks:
                by_task.setdefault(d.parent.name, []).append(d)
    if not by_task:
        raise ConfigError(f"no demonstrations of {cfg.tasks or 'any task'} in {', '.join(cfg.data)}")
    train, val = [], []
    for task, dirs in sorted(by_task.items()):
        dirs = sorted(dirs, key=lambda p: int(p.name.split("_")[1]))
        pool, held = (dirs[:-cfg.val_demos], dirs[-cfg.val_demos:]) if cfg.val_demos else (dirs, [])
        if cfg.max_demos and len(pool) < cfg.max_demos:
            raise ConfigError(f"{task}: {len(pool)} demonstrations for training, --max_demos asks {cfg.max_demos}")
        if not pool:
            raise ConfigError(f"{task}: no demonstration left for training after --val_demos {cfg.val_demos}")
        train += pool[: cfg.max_demos or None]
        val += held
    return train, val


def load_samples(dirs: list[Path], seed: int) -> list:
    """The keyframe samples of the episodes in ``dirs``, clouds cut to :data:`CLOUD_POINTS` (seeded).

    Raises:
        ConfigError: a keyframe or an observation's TCP outside the policy's workspace cube
            (:mod:`hiwe.bc.views`), which its heatmaps could not point at.
    """
    from dataclasses import replace

    from hiwe.bc.data import episode_samples
    from hiwe.bc.views import SCENE_CENTER, SCENE_HALF, inside
    from hiwe.demos.episode import Episode

    rng = np.random.default_rng(seed)
    out = []
    for d in dirs:
        for s in episode_samples(Episode.load(d)):
            if not np.all(inside(np.stack([s.target_position, s.tcp]))):
                raise ConfigError(
                    f"{d}: a keyframe at {np.round(s.target_position, 3).tolist()} m (from the TCP at "
                    f"{np.round(s.tcp, 3).tolist()} m) lies outside the policy's workspace cube (centre "
                    f"{SCENE_CENTER.tolist()} m, half-size {SCENE_HALF} m, hiwe.bc.views): its heatmaps cannot point "
                    "there")
            if len(s.points) > CLOUD_POINTS:
                keep = rng.choice(len(s.points), CLOUD_POINTS, replace=False)
                s = replace(s, points=s.points[keep], colors=s.colors[keep])
            out.append(s)
    return out


def make_batch(samples: list, res: int, rng: np.random.Generator | None, *, translate: float = 0.0,
               yaw_deg: float = 0.0) -> dict:
    """Tensors of a batch: ``views`` (B, 3, C, R, R), ``words``/``offsets``, ``state`` (B, 4), ``heat`` (B, 3, R,
    R) target distributions, ``rot`` (B, 3) bins, ``open``/``linear`` (B,) classes, ``uv`` (B, 3, 2) and
    ``position`` (B, 3) targets after augmentation (``rng`` None: none)."""
    import torch

    from hiwe.bc.model import heatmap_targets, word_batch
    from hiwe.bc.views import SCENE_CENTER, SCENE_HALF, augment_inside, project, render_views

    views, states, uvs, rots, pos = [], [], [], [], []
    for s in samples:
        pts, targets, R = s.points, np.stack([s.target_position, s.tcp]), s.target_rotation[None]
        if rng is not None:
            pts, targets, R = augment_inside(pts, targets, R, rng, translate=translate, yaw_deg=yaw_deg)
        views.append(render_views(pts, s.colors, res))
        states.append([1.0 if s.gripper_open else 0.0, *((targets[1] - SCENE_CENTER) / SCENE_HALF)])
        uvs.append(project(targets[:1], res)[:, 0])
        rots.append(R[0])
        pos.append(targets[0])
    uv = np.stack(uvs)
    words, offsets = word_batch([s.instruction for s in samples], 2048)
    return {"views": torch.from_numpy(np.stack(views)), "words": words, "offsets": offsets,
            "state": torch.tensor(states, dtype=torch.float32), "heat": torch.from_numpy(heatmap_targets(uv, res)),
            "rot": torch.from_numpy(euler_bins(np.stack(rots), 72)),
            "open": torch.tensor([int(s.target_open) for s in samples]),
            "linear": torch.tensor([int(s.target_linear) for s in samples]), "uv": uv, "position": np.stack(pos)}


def euler_bins(R: np.ndarray, bins: int) -> np.ndarray:
    """(B, 3, 3) rotations -> (B, 3) int64 bins of their extrinsic ``xyz`` Euler angles."""
    from scipy.spatial.transform import Rotation

    a = Rotation.from_matrix(R).as_euler("xyz")
    return (np.floor((a + np.pi) / (2 * np.pi) * bins).astype(np.int64)) % bins


def bins_rotation(b: np.ndarray, bins: int) -> np.ndarray:
    """:func:`euler_bins`'s inverse at the bins' centres: (3,) -> (3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", (np.asarray(b) + 0.5) / bins * 2 * np.pi - np.pi).as_matrix()


def losses(model, batch: dict):
    """(total loss, parts) of a batch."""
    import torch.nn.functional as F

    heat, rot, grip, lin = model(batch["views"], batch["words"], batch["offsets"], batch["state"])
    b = heat.shape[0]
    logp = F.log_softmax(heat.reshape(b, 3, -1), -1)
    l_heat = -(batch["heat"].reshape(b, 3, -1) * logp).sum(-1).mean() * 3
    l_rot = F.cross_entropy(rot.reshape(-1, rot.shape[-1]), batch["rot"].reshape(-1), label_smoothing=0.1) * 3
    l_open = F.cross_entropy(grip, batch["open"])
    l_lin = F.cross_entropy(lin, batch["linear"])
    parts = {k: float(v.detach()) for k, v in (("heat", l_heat), ("rot", l_rot), ("open", l_open), ("linear", l_lin))}
    return l_heat + l_rot + l_open + l_lin, parts


def _plot(history: list[dict], file: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    steps = [h["step"] for h in history if "loss" in h]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, [h["loss"] for h in history if "loss" in h], label="training loss (sum of heads)")
    val = [h for h in history if "val_position_error_m" in h]
    if val:
        ax2 = ax.twinx()
        ax2.plot([h["step"] for h in val], [h["val_position_error_m"] for h in val], "o-", color="C1",
                 label="validation position error (m)")
        ax2.set_ylabel("position error, m")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    fig.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(file, dpi=100)
    plt.close(fig)
    return True


def validate(model, samples: list, res: int, batch: int = 16) -> dict:
    """Position error (m, mean), rotation error (degrees, mean) and gripper / linear accuracy on ``samples``
    (no augmentation)."""
    from hiwe.bc.policy import decode

    if not samples:
        return {}
    pos, rot, grip, lin = [], [], [], []
    for i in range(0, len(samples), batch):
        chunk = samples[i:i + batch]
        for s, p in zip(chunk, decode(model, make_batch(chunk, res, None))):
            pos.append(float(np.linalg.norm(p["position"] - s.target_position)))
            c = (np.trace(p["rotation"].T @ s.target_rotation) - 1) / 2
            rot.append(float(np.degrees(np.arccos(np.clip(c, -1, 1)))))
            grip.append(p["open"] == s.target_open)
            lin.append(p["linear"] == s.target_linear)
    return {"val_position_error_m": float(np.mean(pos)), "val_rotation_error_deg": float(np.mean(rot)),
            "val_gripper_accuracy": float(np.mean(grip)), "val_linear_accuracy": float(np.mean(lin)),
            "val_samples": len(samples)}


def train_bc(cfg: TrainBCConfig, *, command: str = "") -> dict:
    """Train (or resume) as ``cfg`` says; returns the report (also ``output_dir/report.json``).

    Raises:
        ConfigError: no demonstrations, or a checkpoint-last of another run.
    """
    import torch
    from tqdm import tqdm

    from hiwe.bc.model import KeyframePolicy

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = Path(cfg.output_dir)
    train_dirs, val_dirs = select_demos(cfg)
    identity = {"train": [str(p.resolve()) for p in train_dirs], "val": [str(p.resolve()) for p in val_dirs],
                "res": cfg.res, "width": cfg.width, "layers": cfg.layers, "seed": cfg.seed, "steps": cfg.steps,
                "format": POLICY_FORMAT}
    train_s, val_s = load_samples(train_dirs, cfg.seed), load_samples(val_dirs, cfg.seed + 1)
    if not train_s:
        raise ConfigError("the training demonstrations have no keyframes")
    torch.manual_seed(cfg.seed)
    model = KeyframePolicy(res=cfg.res, width=cfg.width, layers=cfg.layers)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    warm = max(1, cfg.steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 *
                                              (1 + np.cos(np.pi * min(s, cfg.steps) / cfg.steps)))
    rng = np.random.default_rng(cfg.seed)
    step, history, spent = 0, [], 0.0
    ckpt = out / "checkpoint-last.pt"
    if cfg.resume and ckpt.is_file():
        state = torch.load(ckpt, weights_only=False)
        if state["identity"] != identity:
            raise ConfigError(f"{ckpt} belongs to another run (other data or settings); use another --output_dir "
                              "or --resume False")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        step, history, spent = state["step"], state["history"], state["wall_s"]
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def save() -> None:
        tmp = ckpt.with_suffix(".tmp")
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "step": step,
                    "history": history, "wall_s": spent + time.perf_counter() - t0, "identity": identity}, tmp)
        tmp.replace(ckpt)

    bar = tqdm(total=cfg.steps, initial=step, desc="train bc", unit="step", disable=not cfg.progress)
    leg = 0
    model.train()
    while step < cfg.steps and not (cfg.stop_after and leg >= cfg.stop_after):
        chunk = [train_s[int(i)] for i in rng.integers(0, len(train_s), cfg.batch)]
        batch = make_batch(chunk, cfg.res, rng, translate=cfg.translate, yaw_deg=cfg.yaw_deg)
        loss, parts = losses(model, batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        step, leg = step + 1, leg + 1
        history.append({"step": step, "loss": float(loss.detach()), **parts})
        bar.update(1)
        bar.set_postfix(loss=f"{history[-1]['loss']:.3f}")
        if val_s and (step % cfg.eval_every == 0 or step == cfg.steps):
            model.eval()
            with torch.no_grad():
                v = validate(model, val_s, cfg.res)
            model.train()
            history.append({"step": step, **v})
            bar.write(f"step {step}: validation position error {v['val_position_error_m']:.3f} m, rotation "
                      f"{v['val_rotation_error_deg']:.1f} deg, gripper {v['val_gripper_accuracy']:.2f}")
        if step % cfg.save_every == 0 or step == cfg.steps or (cfg.stop_after and leg >= cfg.stop_after):
            save()
    bar.close()
    wall = spent + time.perf_counter() - t0
    with open(out / "history.jsonl", "w") as f:
        f.writelines(json.dumps(h) + "\n" for h in history)
    losses_ = [h["loss"] for h in history if "loss" in h]
    report = {"format": POLICY_FORMAT, "steps": step, "of": cfg.steps, "finished": step >= cfg.steps,
              "wall_s": round(wall, 1),
              "steps_per_s": round(step / wall, 3) if wall else None,
              "train_demos": len(train_dirs), "val_demos": len(val_dirs), "train_samples": len(train_s),
              "val_samples": len(val_s), "loss_first": losses_[0] if losses_ else None,
              "loss_last": float(np.mean(losses_[-20:])) if losses_ else None,
              "validation": next((h for h in reversed(history) if "val_position_error_m" in h), None),
              "config": asdict(cfg), "command": command,
              "parameters": sum(p.numel() for p in model.parameters())}
    if step >= cfg.steps:
        first = json.loads((train_dirs[0] / "episode.json").read_text())
        torch.save({"format": POLICY_FORMAT, "config": model.config(), "state_dict": model.state_dict(),
                    "cameras": first["cameras"], "image_size": first["image_size"], "train": identity["train"],
                    "tasks": sorted({p.parent.name for p in train_dirs})}, out / "policy.pt")
        report["policy"] = str(out / "policy.pt")
    report["loss_plot"] = str(out / "loss.png") if _plot(history, out / "loss.png") else None
    (out / "report.json").write_text(json.dumps(report, indent=1))
    return report


def cmd_train_bc(cfg: TrainBCConfig) -> int:
    """``hiwe train bc``: trains and prints where the policy is."""
    import sys

    report = train_bc(cfg, command=" ".join(["hiwe", *sys.argv[1:]]))
    v = report["validation"]
    val = f"; validation position error {v['val_position_error_m']:.3f} m" if v else ""
    print(f"{report['steps']}/{report['of']} steps on {report['train_samples']} samples of "
          f"{report['train_demos']} demonstrations in {report['wall_s']:.0f} s; loss {report['loss_first']:.3f} -> "
          f"{report['loss_last']:.3f}{val}")
    if report.get("policy"):
        print(f"policy: {report['policy']}  (hiwe eval --policy bc --checkpoint {cfg.output_dir})")
    return 0

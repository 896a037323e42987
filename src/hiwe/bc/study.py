"""``hiwe train data-scaling``: the paper's data-scaling study as one command sequence, resumable at every step.

::

    hiwe train data-scaling                                  # 3 tasks x {5, 10, 20, 50} x {hiwe, reference}
    hiwe train data-scaling --tasks pick_and_lift --sizes 5 10 --steps 600 --eval_episodes 10

1. **Collect** ``max(sizes)`` successful demonstrations per task from each source (``hiwe collect``): ``hiwe`` (the
   agent with its offline default stages) and ``reference`` (the PRIVILEGED scripted solutions: the stand-in for
   RLBench's scripted demonstrations), into ``OUT/demos/<source>``.
2. **Train** one multi-task keyframe policy per source and size on the first ``size`` demonstrations of each task
   in seed order (``hiwe train bc``), into ``OUT/policies/<source>_<size>``.
3. **Evaluate** every policy on the same held-out seeds (``eval_seed_start`` onwards, never used for collection)
   of every task (``--policy bc``); one line per episode in ``OUT/eval/<source>_<size>.jsonl``.
4. **Fit** success (%) against the number of demonstrations per source by least squares (the paper reports slopes
   0.543 for HiWE's and 0.156 for RLBench's demonstrations), and write ``OUT/scaling.md``, ``OUT/scaling.json`` and
   ``OUT/scaling.png``.

A rerun with the same options finds every finished step done (demonstrations, trained policies, evaluated seeds).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError

PAPER_SLOPES = {"hiwe": 0.543, "reference": 0.156}


@dataclass(frozen=True)
class DataScalingConfig:
    """The data-scaling study: collect, train a keyframe policy per source and size, evaluate, fit."""

    tasks: tuple[str, ...] = ("pick_and_lift", "put_block", "push_block")
    """tasks (one multi-task policy per source and size)"""
    sizes: tuple[int, ...] = (5, 10, 20, 50)
    """demonstrations per task"""
    sources: tuple[str, ...] = ("hiwe", "reference")
    """hiwe (the agent) and/or reference (PRIVILEGED scripted solutions)"""
    eval_episodes: int = 20
    """held-out episodes per task and policy"""
    eval_seed_start: int = 100_000
    """first held-out seed (collection uses seeds from 0)"""
    steps: int = 2000
    """training steps per policy"""
    batch: int = 16
    """training batch"""
    image_size: int = 64
    """recorded camera size, pixels"""
    max_keyframes: int = 12
    """keyframes per evaluated episode"""
    output_dir: str = "outputs/data_scaling"
    """demonstrations, policies, evaluations, table and plot"""
    progress: bool = True
    """progress bars"""

    def __post_init__(self) -> None:
        bad = [s for s in self.sources if s not in PAPER_SLOPES]
        if bad or not self.sources or not self.tasks or not self.sizes or min(self.sizes) < 1:
            raise ConfigError(f"--sources must be among {', '.join(PAPER_SLOPES)} (got {bad or self.sources}); "
                              "--tasks and --sizes non-empty, sizes >= 1")
        if self.eval_episodes < 1 or self.eval_seed_start < max(self.sizes) * 10:
            raise ConfigError("--eval_episodes must be >= 1 and --eval_seed_start above the collection's seeds")


def _collect(cfg: DataScalingConfig, out: Path, log) -> dict:
    from hiwe.demos.collect import CollectConfig, collect

    reports = {}
    for source in cfg.sources:
        for task in cfg.tasks:
            r = collect(CollectConfig(task=task, episodes=max(cfg.sizes), source=source, image_size=cfg.image_size,
                                      formats=(), output_dir=str(out / "demos" / source), progress=cfg.progress,
                                      max_attempts=4 * max(cfg.sizes)))
            reports[f"{source}/{task}"] = {k: r[k] for k in ("episodes", "attempts", "failed", "failures_by_stage",
                                                            "this_run_wall_s", "episode_wall_s_mean")}
            log(f"collect {source} {task}: {r['episodes']} demonstrations from {r['attempts']} attempts")
            if not r["complete"]:
                raise ConfigError(f"{source} produced {r['episodes']} of {max(cfg.sizes)} {task} demonstrations in "
                                  f"{r['attempts']} attempts; see {out / 'demos' / source / 'attempts.jsonl'}")
    return reports


def _train(cfg: DataScalingConfig, out: Path, source: str, size: int, log) -> dict:
    from hiwe.bc.train import POLICY_FORMAT, TrainBCConfig, train_bc

    pdir = out / "policies" / f"{source}_{size}"
    done = pdir / "report.json"
    if done.is_file():
        r = json.loads(done.read_text())
        if r.get("finished") and r.get("steps") == cfg.steps and r.get("format") == POLICY_FORMAT:
            return r
        if r.get("finished"):  # trained for other steps or by an older format: kept aside, trained again
            n = 1 + sum(1 for _ in pdir.parent.glob(f"{pdir.name}.stale*"))
            pdir.rename(pdir.with_name(f"{pdir.name}.stale{n}"))
            log(f"train {source} {size}: the policy there was trained for {r.get('steps')} steps, format "
                f"{r.get('format', 1)}; moved to {pdir.name}.stale{n}, training again")
    r = train_bc(TrainBCConfig(data=(str(out / "demos" / source),), tasks=cfg.tasks, max_demos=size, steps=cfg.steps,
                               batch=cfg.batch, output_dir=str(pdir), progress=cfg.progress, eval_every=cfg.steps))
    log(f"train {source} {size}: {r['wall_s']:.0f} s, loss {r['loss_first']:.2f} -> {r['loss_last']:.2f}")
    return r


def _evaluate(cfg: DataScalingConfig, out: Path, source: str, size: int, log) -> list[dict]:
    from hiwe.env import TaskEnv
    from hiwe.pipeline import AgentConfig, make_agent

    file = out / "eval" / f"{source}_{size}.jsonl"
    file.parent.mkdir(parents=True, exist_ok=True)
    policy = hashlib.sha256((out / "policies" / f"{source}_{size}" / "policy.pt").read_bytes()).hexdigest()[:16]
    # rows of an earlier policy of that name stay in the file, unread
    rows = [r for r in (json.loads(x) for x in file.read_text().splitlines()) if r.get("policy") == policy] \
        if file.is_file() else []
    seen = {(r["task"], r["seed"]) for r in rows}
    agent = None
    for task in cfg.tasks:
        todo = [s for s in range(cfg.eval_seed_start, cfg.eval_seed_start + cfg.eval_episodes) if (task, s) not in seen]
        if not todo:
            continue
        agent = agent or make_agent(AgentConfig(policy="bc", checkpoint=str(out / "policies" / f"{source}_{size}"),
                                                max_keyframes=cfg.max_keyframes))
        env = TaskEnv(task)
        try:
            for seed in todo:
                t0 = time.perf_counter()
                try:
                    res, _ = agent.run_episode(env, seed)
                    row = {"task": task, "seed": seed, "success": bool(res.success),
                           "failed_stage": res.failed_stage, "reason": res.failure_reason,
                           "keyframes": len(res.info.get("keyframes", []))}
                except Exception as e:  # noqa: BLE001 - one episode's bug is recorded; the study goes on
                    row = {"task": task, "seed": seed, "success": False, "failed_stage": "error",
                           "reason": f"{type(e).__name__}: {e}", "keyframes": 0}
                row["wall_s"], row["policy"] = round(time.perf_counter() - t0, 2), policy
                with open(file, "a") as f:
                    f.write(json.dumps(row) + "\n")
                rows.append(row)
        finally:
            env.close()
        ok = [r["success"] for r in rows if r["task"] == task]
        log(f"eval {source} {size} {task}: {sum(ok)}/{len(ok)}")
    return rows


def fit_slope(sizes: list[int], success_pct: list[float]) -> tuple[float, float]:
    """Least-squares line success (%) = intercept + slope * demonstrations: (slope, intercept)."""
    if len(sizes) < 2:
        return float("nan"), float("nan")
    slope, intercept = np.polyfit(np.asarray(sizes, float), np.asarray(success_pct, float), 1)
    return float(slope), float(intercept)


def summarize(cfg: DataScalingConfig, results: dict[tuple[str, int], list[dict]]) -> dict:
    """Per source and size: success % per task and on average; per source the fitted slope."""
    table: dict = {}
    for (source, size), rows in results.items():
        per = {t: 100.0 * float(np.mean([r["success"] for r in rows if r["task"] == t])) for t in cfg.tasks}
        table.setdefault(source, {})[size] = {"per_task": per, "mean": float(np.mean(list(per.values()))),
                                              "episodes": len(rows)}
    fits = {}
    for source, by in table.items():
        sizes = sorted(by)
        slope, icpt = fit_slope(sizes, [by[n]["mean"] for n in sizes])
        fits[source] = {"slope_pct_per_demo": slope, "intercept_pct": icpt, "paper_slope": PAPER_SLOPES[source]}
    return {"table": table, "fits": fits}


def write_outputs(cfg: DataScalingConfig, summary: dict, out: Path, meta: dict) -> str:
    """``scaling.md`` (returned), ``scaling.json``, ``scaling.png`` in ``out``."""
    names = {"hiwe": "HiWE demonstrations (the agent, offline default stages)",
             "reference": "reference demonstrations (PRIVILEGED scripted solutions; RLBench's stand-in)"}
    head = "| source | demos/task | " + " | ".join(cfg.tasks) + " | mean |"
    lines = [head, "|" + "---|" * (len(cfg.tasks) + 3)]
    for source, by in summary["table"].items():
        for n in sorted(by):
            row = by[n]
            lines.append(f"| {source} | {n} | " + " | ".join(f"{row['per_task'][t]:.0f}" for t in cfg.tasks)
                         + f" | {row['mean']:.1f} |")
    lines += ["", "| source | fitted slope (% per demo) | paper's slope |", "|---|---|---|"]
    for source, f in summary["fits"].items():
        lines.append(f"| {names[source]} | {f['slope_pct_per_demo']:.3f} | {f['paper_slope']} |")
    md = "\n".join(lines)
    (out / "scaling.md").write_text(md + "\n")
    (out / "scaling.json").write_text(json.dumps(summary | {"meta": meta}, indent=1, default=str))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return md
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for source, by in summary["table"].items():
        sizes = sorted(by)
        ax.plot(sizes, [by[n]["mean"] for n in sizes], "o-", label=f"{source} (slope "
                f"{summary['fits'][source]['slope_pct_per_demo']:.3f})")
    ax.set_xlabel("demonstrations per task")
    ax.set_ylabel("success, %")
    ax.set_ylim(-2, 102)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=100)
    plt.close(fig)
    return md


def run_study(cfg: DataScalingConfig, log=print) -> dict:
    """Every step of the study (see the module docstring); returns the summary."""
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    meta: dict = {"config": asdict(cfg), "collection": _collect(cfg, out, log), "training": {}}
    results = {}
    for source in cfg.sources:
        for size in sorted(cfg.sizes):
            tr = _train(cfg, out, source, size, log)
            meta["training"][f"{source}_{size}"] = {k: tr.get(k) for k in ("wall_s", "steps", "train_samples",
                                                                            "loss_first", "loss_last")}
            results[(source, size)] = _evaluate(cfg, out, source, size, log)
    meta["wall_s_this_run"] = round(time.perf_counter() - t0, 1)
    summary = summarize(cfg, results)
    log(write_outputs(cfg, summary, out, meta))
    return summary | {"meta": meta}


def cmd_data_scaling(cfg: DataScalingConfig) -> int:
    """``hiwe train data-scaling``."""
    run_study(cfg)
    print(f"written: {Path(cfg.output_dir) / 'scaling.md'}, scaling.json, scaling.png")
    return 0

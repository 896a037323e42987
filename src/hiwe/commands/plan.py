"""``hiwe plan``: what the planner is asked and what it answers, for one task and seed, without moving the robot.

::

    hiwe plan --task pick_and_lift --seed 0                            # the rules planner (offline)
    hiwe plan --task put_block --seed 3 --planner.backend openai \\
        --planner.openai.base_url https://api.deepseek.com --planner.openai.model deepseek-reasoner
    hiwe plan --task push_block --planner.backend hf --planner.hf.model /models/Qwen3-8B --planner.hf.ablation 2d

The episode runs through :meth:`hiwe.pipeline.HiWEAgent.run_episode` exactly as ``hiwe run`` does (observe, point,
lift) and stops at the plan stage, so the planner sees the same scene and the same generator state as in a real
episode (its answers are then the cached ones of ``hiwe run`` with the same options). Printed: the prompt (system and
user messages), each attempt's raw answer, its reasoning if any, why it was rejected (the error fed back), and the
parsed plan; ``--output_dir DIR`` also writes all of it to ``DIR/<task>_seed<seed>/plan.json``. Exit status 0
with a plan, 1 without, 2 on a bad option.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.config import to_dict
from hiwe.errors import ConfigError, PlanningError
from hiwe.pipeline import AgentConfig
from hiwe.planning.base import Planner
from hiwe.types import Plan, SceneDescription


@dataclass(frozen=True)
class PlanCommandConfig(AgentConfig):
    """``hiwe plan``: the agent's options, a task and a seed; what to print and save."""

    task: str = "pick_and_lift"
    """task name (hiwe tasks lists them)"""
    seed: int = 0
    """episode seed (>= 0)"""
    instruction: str | None = None
    """your own instruction (overrides the task's)"""
    system_prompt: bool = True
    """print the system prompt too"""
    output_dir: str | None = None
    """also write the exchange to OUTPUT_DIR/<task>_seed<seed>/plan.json"""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")
        self.check_sections()


class _PlanShown(PlanningError):
    """Ends the episode at the plan stage once the planner has answered (nothing is executed)."""


class _Capture(Planner):
    """Wraps the agent's planner: records the scene it is given and the planner's whole exchange, then stops."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.name = inner.name
        self.reads_image = inner.reads_image  # the agent gives it the same scene as the planner it wraps
        self.scene: SceneDescription | None = None
        self.trace: Any = None
        self.plan_: Plan | None = None
        self.error: PlanningError | None = None

    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        self.scene = scene
        traced = getattr(self.inner, "plan_with_trace", None)
        if traced is not None:  # a language-model planner: the whole exchange
            self.trace = traced(scene, rng=rng)
            self.plan_, self.error = self.trace.plan, self.trace.error
        else:
            try:
                self.plan_ = self.inner.plan(scene, rng=rng)
            except PlanningError as e:
                self.error = e
        raise _PlanShown("hiwe plan stops after planning")


def _rule(title: str) -> str:
    return f"=== {title} " + "=" * max(3, 76 - len(title))


def _sub(title: str) -> str:
    return f"--- {title}"


def print_exchange(cap: _Capture, cfg: PlanCommandConfig, out) -> None:
    """Print the prompt, the attempts and the plan (see the module docstring)."""
    from hiwe.planning.protocol import plan_to_text

    trace = cap.trace
    if trace is not None:
        for m in trace.messages:
            if m["role"] == "system" and not cfg.system_prompt:
                print(_rule("system prompt (not shown: --system_prompt False)"), file=out)
                continue
            print(_rule(f"{m['role']} prompt"), file=out)
            print(m["content"], file=out)
        for k, a in enumerate(trace.attempts, start=1):
            c = a.completion
            flags = [f"finish_reason {c.finish_reason}", f"max_tokens {a.params.get('max_tokens')}"]
            if c.cached:
                flags.append("from the cache")
            if c.usage:
                flags.append(", ".join(f"{key} {v}" for key, v in c.usage.items()))
            print(_rule(f"attempt {k} of at most {1 + getattr(cap.inner, 'plan_retries', 0)}: " + "; ".join(flags)),
                  file=out)
            if c.all_reasoning:
                print(_sub("reasoning"), file=out)
                print(c.all_reasoning, file=out)
            print(_sub("raw answer"), file=out)
            print(c.content.rstrip() if c.content.strip() else "(blank)", file=out)
            if a.error:
                print(_sub(f"rejected: {a.error}"), file=out)
    else:
        print(_rule(f"planner {cap.name}: not a language model (no prompt)"), file=out)
        if cap.plan_ is not None:
            print(_sub("raw answer"), file=out)
            print(cap.plan_.raw_text.rstrip(), file=out)
    if cap.plan_ is not None:
        n = len(cap.plan_.waypoints)
        print(_rule(f"parsed plan: {len(cap.plan_.steps)} steps, {n} waypoints (world frame, metres)"), file=out)
        print(plan_to_text(cap.plan_, decimals=3).rstrip(), file=out)
    else:
        print(_rule("no plan"), file=out)
        print(f"{type(cap.error).__name__}: {cap.error}", file=out)


def exchange_record(cap: _Capture) -> dict[str, Any]:
    """The exchange as plain data (messages, attempts, plan text, error); never an API key."""
    from hiwe.planning.protocol import plan_to_steps

    rec: dict[str, Any] = {"planner": cap.name}
    if cap.trace is not None:
        rec |= {"model": cap.trace.model, "ablation": cap.trace.ablation, "messages": list(cap.trace.messages),
                "attempts": [{"messages_sent": len(a.messages), "params": a.params,
                              "completion": a.completion.to_dict() | {"cached": a.completion.cached},
                              "error": a.error} for a in cap.trace.attempts]}
    rec["plan"] = None if cap.plan_ is None else {"raw_text": cap.plan_.raw_text, "steps": plan_to_steps(cap.plan_)}
    rec["error"] = None if cap.error is None else f"{type(cap.error).__name__}: {cap.error}"
    return rec


def cmd_plan(cfg: PlanCommandConfig) -> int:
    """``hiwe plan``: run the episode up to the plan stage and print the exchange (see the module docstring)."""
    import sys

    from hiwe.env import TaskEnv
    from hiwe.pipeline import HiWEAgent

    agent = HiWEAgent(AgentConfig(pointer=cfg.pointer, planner=cfg.planner, hgm=cfg.hgm, motion=cfg.motion))
    cap = _Capture(agent.planner)
    agent.planner = cap
    env = TaskEnv(cfg.task)
    try:
        model = getattr(cap.inner, "model_name", None)
        ablation = getattr(cfg.planner.backend_config(), "ablation", "none")
        print(f"task {cfg.task}  seed {cfg.seed}  pointer {cfg.pointer.backend}  planner {cfg.planner.backend}"
              + (f"  model {model}" if model else "") + (f"  ablation {ablation}" if ablation != "none" else ""),
              flush=True)
        result, _ = agent.run_episode(env, cfg.seed, instruction=cfg.instruction)
    finally:
        env.close()
    if cap.scene is None:  # the episode ended before the plan stage
        print(f"hiwe plan: the episode ended at the {result.failed_stage} stage: {result.failure_reason}",
              file=sys.stderr)
        return 1
    print(f"instruction: {cap.scene.instruction}")
    print_exchange(cap, cfg, sys.stdout)
    if cfg.output_dir:
        p = Path(cfg.output_dir) / f"{cfg.task}_seed{cfg.seed}" / "plan.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        rec = {"task": cfg.task, "seed": cfg.seed, "instruction": cap.scene.instruction, "config": to_dict(cfg)}
        p.write_text(json.dumps(rec | exchange_record(cap), indent=2, default=float))
        print(f"saved: {p}")
    return 0 if cap.plan_ is not None else 1


__all__ = ["PlanCommandConfig", "cmd_plan", "exchange_record", "print_exchange"]

"""One episode of an agent on a task, its environment closed afterwards (the baselines' tests)."""

from __future__ import annotations

from hiwe.env import TaskEnv


def run(agent, task: str, seed: int):
    """``agent.run_episode`` on a fresh ``task`` environment: (result, artefacts)."""
    env = TaskEnv(task)
    try:
        return agent.run_episode(env, seed)
    finally:
        env.close()

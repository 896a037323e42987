"""``hiwe tasks``: the tasks and their instruction variants; ``--render DIR`` draws each task's front view."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class TasksConfig:
    """List the tasks (and optionally render them)."""

    render: str | None = None
    """also write a front-camera picture of each task to this directory"""
    seed: int = 0
    """episode seed of the rendered scenes (>= 0)"""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")


def cmd_tasks(cfg: TasksConfig) -> int:
    """``hiwe tasks``: every task with its instructions; ``--render DIR`` also writes a picture of each."""
    from hiwe.tasks import TASKS

    for name in TASKS.names():
        cls = TASKS.get(name)
        print(name)
        for ins in cls.instructions:
            print(f"    {ins}")
    if cfg.render:
        from PIL import Image

        from hiwe.env import TaskEnv

        out = Path(cfg.render)
        out.mkdir(parents=True, exist_ok=True)
        for name in TASKS.names():
            env = TaskEnv(name)
            try:
                env.reset(cfg.seed)
                path = out / f"{name}.png"
                Image.fromarray(env.world.render_rgb("front")).save(path)
            finally:
                env.close()
            print(f"wrote {path}")
    return 0

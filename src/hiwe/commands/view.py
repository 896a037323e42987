"""``hiwe view``: open an episode's Rerun recording (the viewer where one can open; otherwise what is in it and how).

::

    hiwe run --task put_block --viz rerun && hiwe view outputs/put_block_seed0
    hiwe view outputs/eval/my_run --summary True        # every recording under a directory, as text tables
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class ViewConfig:
    """Open the ``.rrd`` recordings of an episode directory, an eval run, or a file."""

    path: tyro.conf.Positional[str] = "outputs"
    """an episode directory (its episode.rrd), a directory to search for .rrd files, or an .rrd file"""
    summary: bool = False
    """print each recording's entities, rows and simulated-time span instead of opening the viewer"""
    limit: int = 8
    """open (or summarise) at most this many recordings"""


def recordings(path: str | Path) -> list[Path]:
    """The ``.rrd`` files ``path`` names: itself, or those under it (sorted).

    Raises:
        ConfigError: nothing there, or no recording under it.
    """
    p = Path(path)
    if p.is_file():
        if p.suffix != ".rrd":
            raise ConfigError(f"{p} is not a Rerun recording (.rrd)")
        return [p]
    if not p.is_dir():
        raise ConfigError(f"no such file or directory: {p}")
    found = sorted(p.rglob("*.rrd"))
    if not found:
        raise ConfigError(f"no .rrd recording under {p} (record one with hiwe run --viz rerun, or hiwe eval --viz "
                          "rerun)")
    return found


def has_display() -> bool:
    """Whether a window can open here (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def cmd_view(cfg: ViewConfig) -> int:
    """``hiwe view``."""
    from hiwe.recording import describe_recording, require_rerun

    files = recordings(cfg.path)[: max(cfg.limit, 1)]
    require_rerun()
    beside = Path(sys.executable).parent / "rerun"  # the viewer rerun-sdk installs into this environment
    viewer = str(beside) if beside.is_file() else shutil.which("rerun")
    if cfg.summary or viewer is None or not has_display():
        for f in files:
            print(describe_recording(f), end="\n\n")
        if not cfg.summary:
            why = "no display here" if viewer is not None else "the rerun viewer is not on PATH"
            print(f"({why}; where a display is: rerun {' '.join(str(f) for f in files)})")
        return 0
    print(f"opening {len(files)} recording(s) in the Rerun viewer")
    return subprocess.call([viewer, *map(str, files)])

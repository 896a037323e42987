"""Datasets written from a demonstration store (:mod:`hiwe.demos.collect`): each format a registered writer.

``EXPORTERS`` maps a format name to ``write(episodes, directory, *, suite)``: ``lerobot`` (LeRobot v3.0,
:mod:`hiwe.demos.lerobot`), ``rlbench`` (the RLBench / PerAct layout, :mod:`hiwe.demos.rlbench`) and ``robomimic``
(HDF5, :mod:`hiwe.demos.robomimic`). Third-party formats register the same way::

    from hiwe.demos.export import EXPORTERS
    EXPORTERS.add("mine", "my_package.writer:write")
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from hiwe.demos.episode import Episode
from hiwe.registry import Registry

EXPORTERS = Registry("demonstration format")


def _lerobot(episodes, out: Path, *, suite: str) -> Path:
    from hiwe.demos.lerobot import write_lerobot

    return write_lerobot(episodes, out)


def _rlbench(episodes, out: Path, *, suite: str) -> Path:
    from hiwe.demos.rlbench import write_rlbench

    return write_rlbench(episodes, out)


def _robomimic(episodes, out: Path, *, suite: str) -> Path:
    from hiwe.demos.robomimic import write_robomimic

    write_robomimic(episodes, out, suite=suite)
    return out


EXPORTERS.add("lerobot", _lerobot)
EXPORTERS.add("rlbench", _rlbench)
EXPORTERS.add("robomimic", _robomimic)


def iter_store(root: str | Path) -> Iterator[Episode]:
    """Every episode of the store, by task then seed, loaded one at a time."""
    from hiwe.demos.collect import stored_episodes

    for d in stored_episodes(root):
        yield Episode.load(d)


def export_store(root: str | Path, formats: tuple[str, ...] | list[str]) -> dict[str, Path]:
    """Write each of ``formats`` into ``root/<format>`` from the whole store; returns format -> path.

    Raises:
        UnknownNameError: an unregistered format.
    """
    root = Path(root)
    settings = json.loads((root / "collect.json").read_text()) if (root / "collect.json").is_file() else {}
    writers = {f: EXPORTERS.get(f) for f in formats}  # unknown names fail before anything is written
    return {f: w(iter_store(root), root / f, suite=settings.get("suite", "hiwe")) for f, w in writers.items()}

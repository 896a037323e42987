"""The result store: one JSON record per episode, appended to ``results.jsonl`` and fsync'ed, keyed by episode.

Crash safety: a record is written with one ``write`` of a whole line, flushed and ``fsync``'ed before the run
counts the episode as done, so a run killed at any instant (SIGKILL, power loss) leaves every finished episode on
disk, and at worst one half-written last line, which the next open cuts off. Only the parent process of a run
writes; an exclusive ``flock`` on ``results.jsonl.lock`` keeps a second run off the same store (the kernel drops
the lock when its holder dies, so a killed run never blocks its resume).

Lines: :meth:`hiwe.eval.records.EpisodeRecord.to_json` (read back with ``EpisodeRecord.from_json``); readers take
plain dicts, so older runs and partial records keep reading. Keys: ``record["key"]``
(:func:`hiwe.eval.config.episode_key`). :func:`latest_by_key` keeps one record per key (the last one: a record is
appended again for a key only when ``--retry_errors`` reruns an error), so reruns and resumes never count an episode
twice.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
from pathlib import Path
from typing import Any

from hiwe.errors import ConfigError
from hiwe.eval.records import EpisodeRecord

RESULTS_FILE = "results.jsonl"


def to_jsonable(v: Any) -> Any:
    """Plain JSON data from numpy scalars / arrays, tuples, paths, enums and dataclass-free containers."""
    if isinstance(v, dict):
        return {str(k): to_jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_jsonable(x) for x in v]
    if isinstance(v, float):
        return v if math.isfinite(v) else str(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return to_jsonable(v.tolist())
    if hasattr(v, "value") and isinstance(v.value, (str, int)):  # enums
        return v.value
    return str(v)


def results_path(path: str | Path) -> Path:
    """``path`` itself when it is a ``.jsonl`` file, else ``path/results.jsonl`` (a run directory)."""
    p = Path(path)
    return p if p.suffix == ".jsonl" else p / RESULTS_FILE


def read_records(path: str | Path) -> list[dict]:
    """Every complete record of a results file, in file order (a torn last line is skipped)."""
    p = results_path(path)
    if not p.exists():
        raise ConfigError(f"no results at {p}")
    out = []
    with open(p, "rb") as f:
        for raw in f:
            if not raw.endswith(b"\n"):
                break  # torn last line of a killed run
            line = raw.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def latest_by_key(records: list[dict]) -> dict[str, dict]:
    """key -> the last record stored for it, in first-appearance order of the keys."""
    out: dict[str, dict] = {}
    for r in records:
        k = r.get("key")
        if k is None:
            continue
        if k in out:
            del out[k]  # keep first-appearance order of the *latest* record
        out[k] = r
    return out


class ResultStore:
    """Append-only JSONL store of episode records (single writer, one lock per file).

    Args:
        path: a run directory (``results.jsonl`` inside it) or a ``.jsonl`` file; created when missing.

    Raises:
        ConfigError: another process holds the store's lock (a run on the same store is in progress).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = results_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.path.with_name(self.path.name + ".lock"), "a")
        try:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise ConfigError(f"{self.path} is in use by another run (its lock is held); wait for it or choose "
                              "another --output_dir") from None
        self._repair_tail()
        self._f = open(self.path, "a", encoding="utf-8")
        self.records: dict[str, dict] = latest_by_key(read_records(self.path)) if self.path.stat().st_size else {}

    def _repair_tail(self) -> None:
        """Cut a torn last line (no newline) left by a killed writer."""
        if not self.path.exists():
            self.path.touch()
            return
        size = self.path.stat().st_size
        if size == 0:
            return
        with open(self.path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) == b"\n":
                return
            chunk = 1 << 16
            pos = size
            while pos > 0:
                start = max(0, pos - chunk)
                f.seek(start)
                buf = f.read(pos - start)
                i = buf.rfind(b"\n")
                if i >= 0:
                    f.truncate(start + i + 1)
                    break
                pos = start
            else:
                f.truncate(0)
            f.flush()
            os.fsync(f.fileno())

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def __len__(self) -> int:
        return len(self.records)

    def append(self, record: EpisodeRecord | dict) -> None:
        """Write ``record`` (an :class:`~hiwe.eval.records.EpisodeRecord`, or a dict holding ``key``) durably: one
        line, flushed and fsync'ed. :attr:`records` keeps it as the JSON dict."""
        if isinstance(record, EpisodeRecord):
            record = record.to_json()
        if "key" not in record:
            raise ValueError("a record needs a 'key'")
        line = json.dumps(to_jsonable(record), separators=(",", ":"), allow_nan=False) + "\n"
        self._f.write(line)
        self._f.flush()
        os.fsync(self._f.fileno())
        self.records.pop(record["key"], None)
        self.records[record["key"]] = record

    def close(self) -> None:
        """Close the file and release the lock."""
        if not self._f.closed:
            self._f.close()
        if not self._lock.closed:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_UN)
            self._lock.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

"""Compare two evaluation runs episode by episode: the same (task, seed group, episode) keys, outcomes, failing
stages, failure reasons and simulated times.

    python benchmarks/compare_runs.py outputs/before/results.jsonl outputs/after/results.jsonl

Exit status 0 when every episode of the first run is in the second with the same success, failing stage, failure
reason and simulated time; 1 otherwise (the differences are listed). A run directory may be given for its
results.jsonl. Only the newest record of each key counts (as ``hiwe report`` reads a store).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from hiwe.eval.store import latest_by_key, read_records, results_path  # noqa: E402

FIELDS = ("success", "failed_stage", "failure_reason", "sim_time_s")


def outcomes(path: str) -> dict[tuple, tuple]:
    """(task, seed group, episode) -> the compared fields, of the newest record of each key."""
    return {(r["task"], r["seed"], r["episode"]): tuple(r[f] for f in FIELDS)
            for r in latest_by_key(read_records(results_path(path))).values()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before")
    ap.add_argument("after")
    a = ap.parse_args()
    before, after = outcomes(a.before), outcomes(a.after)
    missing = sorted(set(before) - set(after))
    differ = sorted(k for k in before if k in after and before[k] != after[k])
    print(f"episodes: {len(before)} before, {len(after)} after; missing after: {len(missing)}; differing: "
          f"{len(differ)} (compared: {', '.join(FIELDS)})")
    for k in missing[:20]:
        print(f"  missing: {k}")
    for k in differ[:50]:
        print(f"  {k}: {dict(zip(FIELDS, before[k]))} -> {dict(zip(FIELDS, after[k]))}")
    return 0 if not (missing or differ) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Ship a trained lite pointer: copy its checkpoint into the package, with its recorded check accuracy.

    hiwe train pointer --data outputs/pointing_data --output_dir outputs/lite_pointer --steps 8000
    python benchmarks/ship_lite_pointer.py outputs/lite_pointer/pointer.pt

writes ``src/hiwe/perception/lite/weights/lite_pointer.pt`` (the default ``--pointer.lite.checkpoint``) and
``lite_pointer.json`` beside it: the command and data version that made it, its training report, and its point
accuracy on the fixed check sample (``hiwe.perception.lite.ship.CHECK_SAMPLE``), which the tests score again.
"""

from __future__ import annotations

import argparse
import json
import sys

from hiwe.perception.lite.ship import ship_checkpoint


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="the trained pointer.pt")
    ap.add_argument("--to", default=None, help="destination (default: the package's shipped checkpoint)")
    a = ap.parse_args()
    made_by = ship_checkpoint(a.checkpoint, a.to)
    print(json.dumps(made_by["check"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

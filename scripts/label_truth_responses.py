#!/usr/bin/env python3
"""Add each truth event's expert response to existing truth.json sidecars (bags untouched).

Usage: python scripts/label_truth_responses.py DIR [DIR ...]   (folders of proc_*/truth.json)

Sidecars written by sim.procedures since the response labels exist already carry
them; this gives older ones the same fields (``response``, ``response_cluster``,
``response_shares``) with the same function, ``sim.procedures.event_responses``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from sim.procedures import event_responses


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    n = 0
    for d in argv:
        for f in sorted(Path(d).glob("**/truth.json")):
            t = json.loads(f.read_text())
            t["events"] = event_responses(t["events"], t["strategies"])
            tmp = f.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(t, separators=(",", ":")))
            tmp.replace(f)
            n += 1
    print(f"{n} sidecar(s) labelled")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

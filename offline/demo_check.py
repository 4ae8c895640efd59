"""The demo's acceptance check: the reactive baseline keeps the tip in view >= 95 % of
the time, the RCM error stays below 1 mm, the filter's own check finds no violation, and the
lens-cleaning supervisor does not withdraw the scope (the simulated lens is clean)."""
from __future__ import annotations

import json
import sys


def main(path: str) -> int:
    m = next(iter(json.load(open(path)).values()))
    checks = [("tip in view >= 95 %", m.get("tip in view"), lambda v: v >= 95.0),
              ("max RCM error < 1 mm", m.get("RCM error max"), lambda v: v < 1.0),
              ("filter max violation <= 1e-6", m.get("filter max violation"), lambda v: v <= 1e-6),
              ("no lens-cleaning withdrawal on a clean lens", m.get("cleaning sequences"), lambda v: v == 0)]
    ok = True
    for name, value, good in checks:
        passed = value is not None and good(value)
        ok &= passed
        print(f"[{'PASS' if passed else 'FAIL'}] {name}: {value}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

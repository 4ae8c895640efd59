"""Which code made a file: the one git helper every offline writer of provenance uses."""
from __future__ import annotations

import subprocess
from pathlib import Path

__all__ = ["git_commit", "parse_seeds"]

ROOT = Path(__file__).resolve().parents[1]


def git_commit(*paths: str) -> str:
    """HEAD of the checkout, with '+dirty' when files under ``paths`` (relative to it; none:
    any file) have uncommitted changes; "unknown" outside a git checkout."""
    try:
        c = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                           timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", *paths],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return c + ("+dirty" if dirty else "") if c else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def parse_seeds(text: str) -> list[int]:
    """'0-7,100-119,42' -> [0..7, 100..119, 42] (order kept, duplicates dropped)."""
    out: list[int] = []
    for part in filter(None, (s.strip() for s in text.split(","))):
        a, sep, b = part.partition("-")
        try:
            lo, hi = (int(a), int(b)) if sep else (int(a), int(a))
        except ValueError:
            raise ValueError(f"bad seed range {part!r} (want e.g. 0-7,10)") from None
        if hi < lo:
            raise ValueError(f"bad seed range {part!r}: end before start")
        out += range(lo, hi + 1)
    return list(dict.fromkeys(out))

#!/usr/bin/env python3
"""Feed 1 000 mutated bags to the reader, the player's loading path and recover; write
benchmarks/bag_fuzz.txt.

Each bag (bit flips in header, records, chunks, summary and footer; record lengths set
to extreme values; truncations; moved/doubled/dropped records; wrong, garbage and
mismatched schemas and encodings; payloads that are not their type; damaged
metadata.yaml; empty files and folders) runs in a forked child with a 10 s wall limit
and RLIMIT_AS 2 GiB (offline/bag_fuzz.py). A sample also goes through a real
``python -m lapcam_nodes.bag_player`` process on a private ROS domain (localhost DDS).
The report is written by this script only.

    python scripts/fuzz_bags.py                 # 1000 bags, 2 workers, ~5-10 min on 2 cores
    python scripts/fuzz_bags.py --n 180 --out /tmp/fuzz.txt
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # numpy's pool: not needed, fewer threads to fork past

from offline.bag_fuzz import FAILURES, KINDS, OUTCOMES, FuzzSettings, run_campaign  # noqa: E402


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def _table(summary: dict, target: str) -> list[str]:
    kinds = summary[target]["kinds"]
    cols = [o for o in OUTCOMES if any(o in kinds[k] for k in kinds)] or ["ok"]
    w = max(len(k) for k in KINDS) + 2
    lines = [f"{'kind':<{w}}{'tried':>6}" + "".join(f"{c:>10}" for c in cols)]
    for k in KINDS:
        if k not in kinds:
            continue
        row = kinds[k]
        lines.append(f"{k:<{w}}{sum(row.values()):>6}" + "".join(f"{row.get(c, 0):>10}" for c in cols))
    tot = summary[target]["total"]
    lines.append(f"{'all':<{w}}{summary[target]['tried']:>6}" + "".join(f"{tot.get(c, 0):>10}" for c in cols))
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--player-sample", type=int, default=10)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--mem-gib", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "bag_fuzz.txt")
    ap.add_argument("--json", type=Path, help="also write every case and result as JSON")
    a = ap.parse_args()
    os.nice(10)  # the machine is shared
    load0 = os.getloadavg()
    started = dt.datetime.now(dt.timezone.utc)
    st = FuzzSettings(n=a.n, seed=a.seed, workers=a.workers, player_sample=a.player_sample,
                      timeout_s=a.timeout, mem_limit_bytes=int(a.mem_gib * (1 << 30)))
    t_last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.monotonic()
        if now - t_last[0] > 15 or done == total:
            t_last[0] = now
            print(f"  {done}/{total} children", flush=True)

    camp = run_campaign(st, progress)
    doc = camp.to_json()
    s = doc["summary"]
    load1 = os.getloadavg()
    if a.json:
        a.json.write_text(json.dumps(doc, indent=1))
    rel = lambda p: os.path.relpath(p, ROOT)  # noqa: E731
    out = [
        "Mutated-bag campaign (scripts/fuzz_bags.py; offline/bag_fuzz.py)",
        f"date: {started:%Y-%m-%d %H:%M} UTC   machine: {os.cpu_count()} cpu ({_cpu()}), "
        f"load average {load0[0]:.1f} before, {load1[0]:.1f} after (shared; this run at nice 10)",
        f"command: python scripts/fuzz_bags.py --n {a.n} --seed {a.seed} --workers {a.workers} "
        f"--player-sample {a.player_sample}" + (f" --out {rel(a.out)}" if a.out != ROOT / "benchmarks" / "bag_fuzz.txt" else ""),
        f"limits per child: {st.timeout_s:.0f} s wall, RLIMIT_AS {st.mem_limit_bytes / (1 << 30):.1f} GiB; "
        f"{st.workers} worker(s)",
        f"seeds: 4 bags by BagWriter (zstd, uncompressed, lz4 chunks of 4 KiB; the zstd one also "
        f"unclosed), 60 messages each: 32x24 rgb8 images, 7-joint JointState, String (empty, "
        f"unicode, 3000 chars), lapcam_msgs/DirectionCommand",
        "",
        "Outcomes: ok = all data read/decoded; partial = the readable part read and the damage "
        "reported (a warning line); rejected = one BagError line naming the bag;",
        "failures (must be 0): unclear (BagError without a one-line message naming the bag), "
        "crashed (other exception, traceback or signal), hung (> limit), memory (MemoryError),",
        "lost (fewer messages than lie wholly before the damage), bad_output (the player would "
        "publish bytes that do not deserialise as their type).",
        "",
        f"mutated bags tried: {a.n} (each through 3 targets: {3 * a.n} children)",
    ]
    for target, title in (("reader", "reader: open, list topics, time range, decode every message"),
                          ("player", "player loading path: load_bag + every message it would publish, "
                                     "deserialised as its installed type"),
                          ("recover", "recover: rebuild into a new bag, which must read back whole")):
        t = s[target]
        tot = t["total"]
        out += ["", f"{title}", f"  tried {t['tried']}, ok {tot.get('ok', 0)}, partial {tot.get('partial', 0)}, "
                f"rejected with a clear message {tot.get('rejected', 0)}, failures {t['failures']} "
                f"(crashed {tot.get('crashed', 0)}, hung {tot.get('hung', 0)}, memory {tot.get('memory', 0)})"]
        out += ["  " + ln for ln in _table(s, target)]
    pp = [r for r in camp.results if r.target == "player_process"]
    if pp:
        tot = s["player_process"]["total"]
        out += ["", f"real bag_player processes (python -m lapcam_nodes.bag_player, private domain, "
                f"localhost): {len(pp)} tried, played {tot.get('ok', 0)}, rejected with one error line "
                f"and exit 2 {tot.get('rejected', 0)}, failures {s['player_process']['failures']}"]
        for r in pp:
            out.append(f"  #{r.index:<4} {r.kind:<18} {r.outcome:<9} {r.wall_s:5.1f} s  {r.message[:110]}")
    walls = sorted(r.wall_s for r in camp.results if r.target != "player_process")
    out += ["",
            f"wall time: {camp.wall_s:.0f} s in all; per child median {walls[len(walls) // 2]:.2f} s, "
            f"max {walls[-1]:.2f} s (limit {st.timeout_s:.0f} s)",
            f"peak RSS: worst child {s['peak_rss_kb'] / 1024:.0f} MiB (the forking parent, with rclpy "
            f"and the bag modules loaded, is {camp.baseline_rss_kb / 1024:.0f} MiB of it)"]
    examples: dict[str, str] = {}
    for r in camp.results:
        if r.target == "reader" and r.outcome == "rejected" and r.kind not in examples:
            examples[r.kind] = r.message
    out += ["", "one rejection message per kind (reader):"]
    out += [f"  {k}: {examples[k][:160]}" for k in KINDS if k in examples]
    fails = [r for r in camp.results if r.outcome in FAILURES]
    out += ["", f"failures: {len(fails)}"]
    out += [f"  #{r.index} {r.kind} {r.target} {r.outcome}: {r.detail[:80]} :: {r.message[:200]}"
            for r in fails[:50]]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(out) + "\n")
    print("\n".join(out))
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())

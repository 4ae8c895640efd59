#!/usr/bin/env python3
"""Scaling of the miner: wall time per stage and peak memory for M events (benchmarks/mining.txt).

Usage: nice -n 10 python scripts/bench_mining.py [--sizes 1000,5000,20000] [--events DIR ...]
       [--out benchmarks/mining_scaling.json] [--timeout 1800] [--bench benchmarks/mining.txt]
       python scripts/bench_mining.py --render benchmarks/mining_scaling.json   # text section only

Events: drawn (with replacement) from parsed events under --events (default: a
synthetic mix of four kinds when none is given), jittered by 5 % per dimension and
laid out as procedures of 50 events, so the graph has the real density of temporal
and attribute neighbours.  Each size runs in its own process (peak RSS = that
process's ru_maxrss; wall and CPU seconds, since the machine is shared) with the default parameters (config/mining.json): fit (all
stages) and predict of 200 new events.  When the event folders hold truth sidecars, each
copy carries its source event's expert-response label and the row gives the purity / NMI of
the fitted clusters against them (does the clustering stay as good at this M?).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def make_events(M: int, sources: list[str], seed: int = 0):
    import numpy as np

    from offline.events.representation import FEATURE_NAMES, type_mask
    from offline.mining.features import EventTable, find_event_files, load_event_files

    rng = np.random.default_rng(seed)
    if sources:
        base = load_event_files([f for s in sources for f in find_event_files(s)])
        X0, M0, T0, D0 = base.x, base.mask, base.types, base.t_e - base.t_s
    else:
        kinds = ["interaction", "depth", "visibility", "contamination"]
        T0 = np.array([kinds[i % 4] for i in range(200)])
        M0 = np.array([type_mask(t) for t in T0])
        X0 = np.where(M0, rng.normal(1, 0.5, M0.shape), 0.0)
        D0 = rng.uniform(0.6, 3.0, 200)
    pick = rng.integers(0, len(X0), M)
    x = np.where(M0[pick], X0[pick] * rng.normal(1.0, 0.05, (M, X0.shape[1])), 0.0)
    per = 50
    n_v = (M + per - 1) // per
    video = np.repeat(np.arange(n_v), per)[:M]
    t_s = np.zeros(M)
    for v in range(n_v):
        idx = np.flatnonzero(video == v)
        gaps = rng.uniform(0.0, 3.0, idx.size)
        t_s[idx] = np.cumsum(gaps + np.r_[0.0, D0[pick[idx]][:-1]])
    t_e = t_s + D0[pick]
    tb = EventTable(x, M0[pick].copy(), T0[pick].astype("<U16"), np.array([""] * M, "<U16"), t_s, t_e, video,
                    [f"v{v}" for v in range(n_v)], [""] * n_v, [{"parallax_depth": "on"} for _ in range(n_v)])
    assert len(FEATURE_NAMES) == x.shape[1]
    tb.source_index = pick if sources else None      # which real event each one is a jittered copy of
    return tb


def source_labels(sources: list[str]):
    """Expert-response labels of the real events (when the folders hold truth sidecars), else None."""
    from pathlib import Path as _P

    from offline.mining.evaluate import load_labelled

    dirs = [str(_P(s).parent) if _P(s).name == "events" else s for s in sources]
    try:
        _, lab, _ = load_labelled(dirs)
    except (OSError, ValueError, KeyError):
        return None
    return lab


def child(M: int, sources: list[str]) -> dict:
    from offline.mining.miner import StrategyMiner
    from offline.mining.params import load_params

    tb = make_events(M, sources)
    new = make_events(200, sources, seed=1)
    t0, c0 = time.perf_counter(), time.process_time()
    m = StrategyMiner(load_params(ROOT / "config" / "mining.json")).fit(tb)
    fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
    t1 = time.perf_counter()
    m.predict(new)
    pred_s = time.perf_counter() - t1
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # MiB (Linux: KiB)
    stages = {"adjacency_s": round(m.timings_["adjacency_s"], 3), **m.model_.timings_}
    quality = {}
    lab = source_labels(sources) if sources else None
    if lab is not None:   # each copy carries its source event's label: are the clusters still as pure at this M?
        from offline.mining.metrics import nmi, purity

        y = [lab[i] for i in tb.source_index]
        quality = {"purity": round(purity(m.labels_, y), 4), "nmi": round(nmi(m.labels_, y), 4)}
    return {"M": M, "fit_s": round(fit_s, 2), "fit_cpu_s": round(fit_cpu, 2), "predict_200_s": round(pred_s, 2), "peak_rss_mib": round(rss, 1),
            "stages": stages, "edges_S": int(m.model_.S_.nnz), "edges_A": int(m.model_.A_.nnz),
            "edges_G": int(m.model_.G_.nnz), "gaae_epochs": int(getattr(m.model_, "gaae_epochs_run_", 0)),
            "nmf_iter": int(m.model_.n_iter_), "torch_threads": 1, "quality": quality}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1000,5000,20000")
    ap.add_argument("--events", nargs="*", default=[])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "mining_scaling.json"))
    ap.add_argument("--timeout", type=float, default=1800)
    ap.add_argument("--bench", default=str(ROOT / "benchmarks" / "mining.txt"),
                    help="text file whose '# Scaling' section is rewritten ('' = none)")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--render", help="only rewrite the text section from a saved --out JSON")
    a = ap.parse_args()
    if a.render:
        d = json.loads(Path(a.render).read_text())
        write_scaling_section(Path(a.bench), d["rows"], d["when"], d["loadavg"])
        return 0
    if a.child:
        print(json.dumps(child(a.child, a.events)))
        return 0
    rows = []
    for M in [int(s) for s in a.sizes.split(",")]:
        t0 = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, __file__, "--child", str(M), "--events", *a.events],
                               capture_output=True, text=True, timeout=a.timeout)
        except subprocess.TimeoutExpired:
            rows.append({"M": M, "error": f"timeout after {a.timeout:.0f} s"})
            print(rows[-1], flush=True)
            continue
        if r.returncode != 0:
            rows.append({"M": M, "error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "failed"})
        else:
            rows.append({**json.loads(r.stdout.strip().splitlines()[-1]), "wall_s": round(time.perf_counter() - t0, 1)})
        print(json.dumps(rows[-1]), flush=True)
    import os

    load = os.getloadavg()
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    Path(a.out).write_text(json.dumps({"rows": rows, "loadavg": [round(v, 2) for v in load],
                                       "cpus": os.cpu_count(), "when": when}, indent=1))
    if a.bench:
        write_scaling_section(Path(a.bench), rows, when, load)
    return 0


def write_scaling_section(bench: Path, rows: list, when: str, load) -> None:
    """Replace the '# Scaling' section of benchmarks/mining.txt (eval_mining.py writes the rest)."""
    lines = [f"# Scaling (scripts/bench_mining.py), {when}, load {[round(v, 1) for v in load]}, "
             f"{os.cpu_count()} cores shared; wall and CPU seconds (CPU = what a quiet core needs)",
             f"{'M':>6} {'fit wall':>9} {'fit CPU':>8} {'peak RSS':>9}  stage wall / CPU s: similarity, "
             "self-expression, embedding, NMF; predict 200; GAAE epochs, NMF iterations; purity / NMI "
             "against the source events' labels"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['M']:>6}  {r['error']}")
            continue
        st = r["stages"]
        cells = ", ".join(f"{st[k + '_s']:.1f}/{st[k + '_cpu_s']:.1f}" for k in
                          ("similarity", "self_expression", "embedding", "nmf"))
        lines.append(f"{r['M']:>6} {r['fit_s']:>8.1f}s {r['fit_cpu_s']:>7.1f}s {r['peak_rss_mib']:>6.0f} MiB  {cells}; "
                     f"{r['predict_200_s']:.1f} s; {r.get('gaae_epochs', '-')}, {r.get('nmf_iter', '-')}; "
                     + (f"{r['quality']['purity']:.3f} / {r['quality']['nmi']:.3f}" if r.get("quality") else "-"))
    old = bench.read_text() if bench.is_file() else ""
    head = old[:old.index("# Scaling")] if "# Scaling" in old else old
    bench.write_text(head + "\n".join(lines) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())

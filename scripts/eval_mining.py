#!/usr/bin/env python3
"""Evaluate the strategy miner on simulated procedures; write the figures of docs/mining.md.

Usage:
    nice -n 10 python scripts/eval_mining.py --tune /tmp/lapcam_procedures/tune \
        --heldout /tmp/lapcam_procedures/heldout [--params config/mining.json] [--quick]

Each DIR holds proc_*/truth.json (with the per-event ``response``: run
scripts/label_truth_responses.py on sidecars older than it) and DIR/events/*.events.json
from ``python -m offline.events parse-dir``.  Writes:
    docs/mining/figures.json          every number (tables, K ablation, label counts)
    docs/mining/k_ablation.png        NMI and intra-cluster variance against K
    docs/mining/knowledge_base_sim.yaml   the knowledge base mined from the tuning procedures
    benchmarks/mining.txt             the tables as text (appended to by bench_mining.py's rows)
Nothing is tuned here: the parameters are the given file's.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def table_text(res: dict) -> str:
    lines = []
    cols = ("in_sample_tune", "in_sample_heldout", "out_of_sample_heldout")
    lines.append(f"{'method':<40} " + " ".join(f"{c:>28}" for c in cols))
    lines.append(f"{'':<40} " + " ".join(f"{'purity  NMI   Var  #cl':>28}" for _ in cols))
    for name, r in res["table"].items():
        cells = []
        for c in cols:
            s = r.get(c)
            cells.append(f"{s['purity']:.3f} {s['nmi']:.3f} {s['var_intra']:.3f} {s['clusters']:>3}" if s else "-")
        lines.append(f"{name:<40} " + " ".join(f"{x:>28}" for x in cells))
    lines.append("")
    lines.append("K ablation (WSBGC): K, in-sample tune purity/NMI/Var, out-of-sample held-out purity/NMI/Var")
    for r in res["k_ablation"]:
        a, b = r["in_sample_tune"], r["out_of_sample_heldout"]
        lines.append(f"  K={r['K']:>2}  {a['purity']:.3f} {a['nmi']:.3f} {a['var_intra']:.3f}   "
                     f"{b['purity']:.3f} {b['nmi']:.3f} {b['var_intra']:.3f}")
    return "\n".join(lines)


def plot_k(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = [r["K"] for r in res["k_ablation"]]
    fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=110)
    for key, style, lab in (("out_of_sample_heldout", "-o", "NMI held-out (predict)"),
                            ("in_sample_tune", "--s", "NMI tuning (fit_predict)")):
        ax.plot(ks, [r[key]["nmi"] for r in res["k_ablation"]], style, color="C0", label=lab)
    ax.set_xlabel("K")
    ax.set_ylabel("NMI", color="C0")
    ax.set_xticks(ks)
    ax2 = ax.twinx()
    for key, style, lab in (("out_of_sample_heldout", "-o", "Var held-out"), ("in_sample_tune", "--s", "Var tuning")):
        ax2.plot(ks, [r[key]["var_intra"] for r in res["k_ablation"]], style, color="C3", label=lab)
    ax2.set_ylabel("intra-cluster variance", color="C3")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")
    ax.set_title("WSBGC: K ablation on the simulated procedures", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tune", nargs="+", required=True)
    ap.add_argument("--heldout", nargs="+", required=True)
    ap.add_argument("--params", default=str(ROOT / "config" / "mining.json"))
    ap.add_argument("--quick", action="store_true", help="no ablations, K in {12} only")
    ap.add_argument("--docs", default=str(ROOT / "docs" / "mining"))
    ap.add_argument("--bench", default=str(ROOT / "benchmarks" / "mining.txt"))
    a = ap.parse_args()
    from offline.mining.evaluate import evaluate_sets, load_labelled
    from offline.mining.knowledge_base import git_commit, kb_hash, save_knowledge_base
    from offline.mining.miner import StrategyMiner
    from offline.mining.params import load_params

    p = load_params(a.params)
    t0 = time.perf_counter()
    res = evaluate_sets(a.tune, a.heldout, p, ks=(12,) if a.quick else (8, 10, 12, 14, 16),
                        with_ablations=not a.quick, say=lambda s: print(s, flush=True))
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    res["loadavg"] = [round(v, 2) for v in os.getloadavg()]
    res["code_version"] = git_commit()
    res["params"] = p.to_dict()
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    (docs / "figures.json").write_text(json.dumps(res, indent=1))
    plot_k(res, docs / "k_ablation.png")
    tb, _, _ = load_labelled(a.tune)
    m = StrategyMiner(p).fit(tb)
    kb = m.knowledge_base(tb, {"code_version": git_commit(), "events_files": [str(x) for x in a.tune],
                              "procedures": tb.videos, "params": p.to_dict(), "events": len(tb)})
    kb["provenance"]["kb_hash"] = kb_hash(kb)
    save_knowledge_base(kb, docs / "knowledge_base_sim.yaml")
    text = table_text(res)
    head = (f"# Strategy mining (scripts/eval_mining.py), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
            f"code {res['code_version']}, load {res['loadavg']}\n"
            f"# tuning: {res['tune']['events']} events of {len(res['tune']['procedures'])} procedures; "
            f"held-out: {res['heldout']['events']} events of {len(res['heldout']['procedures'])} procedures\n")
    bench = Path(a.bench)
    old = bench.read_text() if bench.is_file() else ""
    keep = old[old.index("# Scaling"):] if "# Scaling" in old else ""
    bench.write_text(head + text + "\n\n" + keep)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

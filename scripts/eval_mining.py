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
    docs/mining/results.md            the tables (as benchmarks/mining.txt's head), for the docs
    benchmarks/mining.txt             the tables as text (appended to by bench_mining.py's rows)
Nothing is tuned here: the parameters are the given file's.

    nice -n 10 python scripts/eval_mining.py --tune ... --heldout ... --attempts
writes docs/mining/attempts.{json,md} instead: every variant tried against the
defaults (ATTEMPTS below), averaged over seeds 0-2: in-sample tuning, tuning
cross-fit (fit on two tuning procedures, predict the other two: what the choices
were made on) and out-of-sample held-out (reported only).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


# the previous defaults (before the context block, soft-direction action and the faster GAAE / NMF)
_OLD = {"graph": {"group_weights": {"kin": 1.0, "bio": 1.0, "nav": 1.0, "vis": 1.0, "time": 1.0, "act": 10.0},
                  "action_encoding": "normalised", "context_weight": 0.0},
        "wsbgc": {"nmf_tol": 1e-5, "gaae_max_degree": 0}}
_STATE03 = {"kin": 0.3, "bio": 0.3, "nav": 0.3, "vis": 0.3, "time": 0.3, "act": 3.0}
ATTEMPTS = {
    "previous defaults (act x10, type block, normalised action)": _OLD,
    "previous + context block (weight 2)": {**_OLD, "graph": {**_OLD["graph"], "context_weight": 2.0}},
    "previous + context block (weight 5)": {**_OLD, "graph": {**_OLD["graph"], "context_weight": 5.0}},
    "previous + context block (weight 10)": {**_OLD, "graph": {**_OLD["graph"], "context_weight": 10.0}},
    "previous + soft-direction action, act 3, state 0.3": {**_OLD, "graph": {
        **_OLD["graph"], "action_encoding": "soft_direction", "group_weights": _STATE03}},
    "context 2 + soft-direction, act 3, state 0.3 (old GAAE / NMF)": {"wsbgc": _OLD["wsbgc"]},
    "  + NMF tol 1e-4 (old GAAE)": {"wsbgc": {"gaae_max_degree": 0}},
    "defaults (+ GAAE degree cap 10)": {},
    "defaults, GAAE degree cap 16": {"wsbgc": {"gaae_max_degree": 16}},
    "defaults, GAAE early stop (tol 1e-3)": {"wsbgc": {"gaae_tol": 1e-3}},
    "defaults, GAAE 50 epochs": {"wsbgc": {"gaae_epochs": 50}},
    "defaults, lambda 0.3": {"wsbgc": {"lam": 0.3}},
    "defaults, mu 0.8": {"wsbgc": {"mu": 0.8}},
    "defaults, embed_mix 0.25": {"wsbgc": {"embed_mix": 0.25}},
    "defaults, 3 NMF restarts": {"wsbgc": {"nmf_restarts": 3}},
    "defaults, context pad 0 s": {"graph": {"context_pad_s": 0.0}},
    "defaults, state 0.1": {"graph": {"group_weights": {**_STATE03, **{g: 0.1 for g in ("kin", "bio", "nav", "vis", "time")}}}},
    "defaults, act 5": {"graph": {"group_weights": {**_STATE03, "act": 5.0}}},
    "defaults, type weight 4": {"graph": {"type_weight": 4.0}},
    "defaults, hard direction (d_i itself) as the action": {"graph": {"action_encoding": "direction"}},
    "defaults, pan deadband 1.5 degrees": {"kb": {"pan_deadband_deg": 1.5}},
    "defaults, pan deadband 1.0 degrees": {"kb": {"pan_deadband_deg": 1.0}},
    "defaults, pan deadband 0.5 degrees": {"kb": {"pan_deadband_deg": 0.5}},
}


def attempts_text(rows: list) -> str:
    out = ["| variant | tuning in-sample purity / NMI | tuning cross-fit purity / NMI | held-out out-of-sample purity / NMI |",
           "|---|---|---|---|"]
    for r in rows:
        cell = lambda k: f"{r[k + '_purity']:.3f} / {r[k + '_nmi']:.3f}"  # noqa: E731
        out.append(f"| {r['name'].strip()} | {cell('tune_in')} | {cell('tune_cv')} | {cell('heldout_oos')} "
                   f"(sd {r['heldout_oos_purity_sd']:.3f} / {r['heldout_oos_nmi_sd']:.3f}) |")
    return "\n".join(out)


def labels_and_kb_md(res: dict) -> str:
    """Markdown: the expert-response label counts of the detected events per set, and the
    knowledge base mined from the tuning procedures beside its clusters' majority response."""
    names = sorted({k for sp in ("tune", "heldout") for k in res[sp]["label_counts"]},
                   key=lambda k: -sum(res[sp]["label_counts"].get(k, 0) for sp in ("tune", "heldout")))
    L = ["### Expert-response labels of the detected events", "",
         "| set | events | matched to a truth event | " + " | ".join(names) + " |",
         "|---|---|---|" + "---|" * len(names)]
    for sp, title in (("tune", "tuning"), ("heldout", "held-out")):
        r = res[sp]
        L.append(f"| {title} ({', '.join(r['procedures'])}) | {r['events']} | {r['matched']} | "
                 + " | ".join(str(r["label_counts"].get(k, 0)) for k in names) + " |")
    L += ["", "### Knowledge base mined from the tuning procedures (`knowledge_base_sim.yaml`) against the "
          "majority expert response of each cluster", "",
          "| cluster | size | name (rules) | dominant type | direction (du, dv, dz) | majority expert response (share) |",
          "|---|---|---|---|---|---|"]
    for c in res.get("knowledge_base", []):
        d = ", ".join(f"{v:+d}" if v else "0" for v in c["direction"])
        m = c.get("majority_label") or {}
        L.append(f"| {c['cluster']} | {c['size']} | {c['name']} | {c['dominant_type']} | ({d}) | "
                 f"{m.get('label', '-')} ({m.get('share', float('nan')):.2f}) |")
    return "\n".join(L)


def table_text(res: dict) -> str:
    lines = []
    cols = ("in_sample_tune", "in_sample_heldout", "out_of_sample_heldout")
    lines.append(f"{'method':<62} " + " ".join(f"{c:>28}" for c in cols))
    lines.append(f"{'':<62} " + " ".join(f"{'purity  NMI   Var  #cl':>28}" for _ in cols))
    for name, r in res["table"].items():
        cells = []
        for c in cols:
            s = r.get(c)
            cells.append(f"{s['purity']:.3f} {s['nmi']:.3f} {s['var_intra']:.3f} {s['clusters']:>3}" if s else "-")
        lines.append(f"{name:<62} " + " ".join(f"{x:>28}" for x in cells))
    if res.get("seed_spread"):
        sp_ = res["seed_spread"]
        for c in ("in_sample_tune", "out_of_sample_heldout"):
            pu = [r[c]["purity"] for r in sp_]
            nm = [r[c]["nmi"] for r in sp_]
            lines.append(f"WSBGC over random_state 0-{len(sp_) - 1}, {c}: purity {sum(pu) / len(pu):.3f} "
                         f"[{min(pu):.3f}, {max(pu):.3f}], NMI {sum(nm) / len(nm):.3f} [{min(nm):.3f}, {max(nm):.3f}]")
    if res.get("label_bounds"):
        lines.append("")
        lines.append("Label bounds (groups of equal discrete descriptors; 'merged' = each group given its majority "
                     "label: an oracle that uses the labels)")
        lines.append(f"{'descriptors':<46} {'set':<8} {'groups purity NMI #':>22} {'merged purity NMI #':>22}")
        for split, rows in res["label_bounds"].items():
            for name, r in rows.items():
                g, m = r["groups"], r["merged_by_majority_label"]
                lines.append(f"{name:<46} {split:<8} {g['purity']:>10.3f} {g['nmi']:.3f} {g['clusters']:>3} "
                             f"{m['purity']:>10.3f} {m['nmi']:.3f} {m['clusters']:>3}")
    if res.get("window_shift"):
        lines.append("")
        lines.append("Hand rule (type x direction label) with the action measured over [t_s + lead, t_e + lag] "
                     "(the parsed image signals, lateral axes too): purity NMI #groups")
        for split, rows in res["window_shift"].items():
            lines.append(f"  {split:<8} " + "; ".join(f"+{r['lead_s']:g}/+{r['lag_s']:g} s: {r['purity']:.3f} "
                                                     f"{r['nmi']:.3f} {r['clusters']}" for r in rows))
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
    ap.add_argument("--attempts", action="store_true", help="compare ATTEMPTS (3 seeds) -> docs/mining/attempts.*")
    ap.add_argument("--docs", default=str(ROOT / "docs" / "mining"))
    ap.add_argument("--bench", default=str(ROOT / "benchmarks" / "mining.txt"))
    a = ap.parse_args()
    from offline.mining.evaluate import evaluate_sets, load_labelled
    from offline.mining.knowledge_base import git_commit, kb_hash, save_knowledge_base
    from offline.mining.miner import StrategyMiner
    from offline.mining.params import load_params

    p = load_params(a.params)
    t0 = time.perf_counter()
    if a.attempts:
        from offline.mining.evaluate import compare_variants

        rows = compare_variants(a.tune, a.heldout, p, ATTEMPTS, say=lambda s: print(s, flush=True))
        docs = Path(a.docs)
        docs.mkdir(parents=True, exist_ok=True)
        meta = {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "code_version": git_commit(),
                "loadavg": [round(v, 2) for v in os.getloadavg()], "wall_s": round(time.perf_counter() - t0, 1),
                "base_params": p.to_dict()}
        (docs / "attempts.json").write_text(json.dumps({**meta, "rows": rows}, indent=1))
        text = attempts_text(rows)
        (docs / "attempts.md").write_text(
            f"<!-- written by scripts/eval_mining.py --attempts, {meta['when']}, code {meta['code_version']} -->\n"
            "Mean over random_state 0-2 (sd of the held-out figure over the seeds in brackets). Choices were made "
            "on the tuning columns only; the held-out column is reported, never used to choose.\n\n" + text + "\n")
        print(text)
        return 0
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
    (docs / "results.md").write_text(f"<!-- written by scripts/eval_mining.py -->\n```\n{head}{text}\n```\n\n"
                                     + labels_and_kb_md(res) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

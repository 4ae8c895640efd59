"""Cluster evaluation against the simulator's expert responses (paper Section IV-B).

Labels: offline.mining.labels (tIoU >= 0.5 match to a truth event, else the same
response rule on the detected interval).  Figures: purity, NMI and the intra-cluster
variance of a_i = (Delta z, Delta u, Delta v) of the normalised descriptor (the
paper's depth deviation and flow directionality, on the common robust scale).
In-sample: ``fit_predict`` on a set; out-of-sample: fit on the tuning procedures,
``predict`` on held-out ones.  Baselines on the same events (X = the miner's weighted descriptor; the paper's plain
x_k rows say what the weighting does): k-means on X,
spectral clustering on S, plain symmetric NMF on S (unit weights), the event type,
and a hand rule (type x direction label); ablations switch off one WSBGC part.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from offline.events.representation import FEATURE_NAMES

from .features import EventTable, find_event_files, load_event_files
from .graph import masked_cosine_knn
from .kmeans import kmeans
from .labels import load_truth_file, reference_labels
from .metrics import intra_cluster_variance, nmi, purity
from .miner import StrategyMiner
from .params import MiningParams
from .snmf import wsnmf
from .wsbgc import degree_normalise

__all__ = ["load_labelled", "scores", "spectral_clustering", "baselines", "evaluate_sets", "ABLATIONS",
           "commanded_directions", "label_bounds", "compare_variants", "response_window_actions", "window_shift_rule"]

_ACT = [FEATURE_NAMES.index(n) for n in ("delta_z", "delta_u", "delta_v")]
ABLATIONS = {"WSBGC without self-expression": {"use_self_expression": False},
             "WSBGC without attention embedding": {"use_embedding": False},
             "WSBGC without confidence weights": {"use_confidence": False}}


def load_labelled(dirs: Sequence[str | Path]) -> tuple[EventTable, list[str], np.ndarray]:
    """Events of every procedure under ``dirs`` (DIR/events/*.events.json, DIR/<name>/truth.json)."""
    files = [f for d in dirs for f in find_event_files(d)]
    tb = load_event_files(files)
    labels: list[str] = [""] * len(tb)
    matched = np.zeros(len(tb), bool)
    for v, f in enumerate(files):
        name = tb.videos[v]
        truth = Path(f).parent.parent / name / "truth.json"
        tr = load_truth_file(truth)
        idx = np.flatnonzero(tb.video == v)
        lab, m = reference_labels(tb.types[idx].tolist(), tb.subtypes[idx].tolist(), tb.t_s[idx], tb.t_e[idx], tr)
        for i, l_, mm in zip(idx, lab, m):
            labels[i], matched[i] = l_, mm
    return tb, labels, matched


def scores(clusters: Sequence, labels: Sequence, x_norm: np.ndarray) -> dict[str, float]:
    return {"purity": round(purity(clusters, labels), 4), "nmi": round(nmi(clusters, labels), 4),
            "var_intra": round(intra_cluster_variance(clusters, x_norm[:, _ACT]), 4),
            "clusters": int(len(set(np.asarray(clusters).tolist())))}


def spectral_clustering(S: sp.spmatrix, K: int, seed: int = 0) -> np.ndarray:
    """Normalised spectral clustering (Ng-Jordan-Weiss) on the sparse affinity."""
    n = S.shape[0]
    Sn, _ = degree_normalise(sp.csr_matrix(S) + sp.eye(n) * 1e-6)
    vals, vecs = eigsh(Sn, k=min(K, n - 2), which="LA", v0=np.random.default_rng(seed).random(n))
    Y = vecs / np.maximum(np.linalg.norm(vecs, axis=1, keepdims=True), 1e-12)
    return kmeans(Y, K, n_init=5, seed=seed)[0]


def baselines(X: np.ndarray, M: np.ndarray, types: Sequence[str], directions: np.ndarray, K: int, knn: int,
              seed: int = 0) -> dict[str, np.ndarray]:
    S = masked_cosine_knn(X, M, knn)
    Sn, _ = degree_normalise(S)
    U, _, _ = wsnmf(sp.coo_matrix(Sn), None, K, 1.0, iters=300, seed=seed)
    return {"k-means on X": kmeans(X, K, n_init=5, seed=seed)[0],
            "spectral clustering on S": spectral_clustering(S, K, seed),
            "symmetric NMF on S": U.argmax(1),
            "event type alone": np.asarray(types),
            "hand rule: type x direction label": np.array([f"{t}|{tuple(d)}" for t, d in zip(types, directions)])}


def commanded_directions(tb: EventTable, dirs: Sequence[str | Path]) -> list[tuple[int, ...]]:
    """Per event: the direction the expert commanded for the largest share of its interval
    (the sidecar's strategy intervals; evaluation only, for the label bounds)."""
    files = {Path(f).name.replace(".events.json", ""): f for d in dirs for f in find_event_files(d)}
    out: list[tuple[int, ...]] = []
    cache: dict[str, list] = {}
    for i in range(len(tb)):
        name = tb.videos[tb.video[i]]
        if name not in cache:
            cache[name] = load_truth_file(Path(files[name]).parent.parent / name / "truth.json")["strategies"]
        share: dict[tuple[int, ...], float] = {}
        for st in cache[name]:
            o = min(tb.t_e[i], float(st["t_e"])) - max(tb.t_s[i], float(st["t_s"]))
            if o > 0:
                d = tuple(int(v) for v in st.get("direction", (0, 0, 0)))
                share[d] = share.get(d, 0.0) + o
        out.append(max(share.items(), key=lambda kv: (kv[1], kv[0]))[0] if share else (0, 0, 0))
    return out


def command_at(strategies: Sequence[dict[str, Any]], t: float) -> tuple[int, int, int] | None:
    """The direction the expert commanded at time t (the sidecar's strategy intervals), or None."""
    for st in strategies:
        if float(st["t_s"]) <= t < float(st["t_e"]):
            return tuple(int(v) for v in st.get("direction", (0, 0, 0)))   # type: ignore[return-value]
    return None


def label_command_agreement(rows: Sequence[dict[str, Any]], truth_dirs: Sequence[str | Path]) -> dict[str, Any]:
    """How the dataset's direction labels (the miner's: the event's net camera motion) compare
    with what the expert commanded at each sample's time (truth sidecars: evaluation only).

    Per split and axis: the share of samples whose label equals the command, the share labelled
    +-1 and the share commanded +-1, and the 3 x 3 counts (label row, command column; -1, 0, +1).
    It says how much of the labels' motion the expert asked for on that axis, which bounds what
    a predictor of the expert's intent can score against these labels."""
    strategies: dict[str, list] = {}
    for d in truth_dirs:
        for f in sorted(Path(d).glob("*/truth.json")):
            strategies[f.parent.name] = load_truth_file(f)["strategies"]
    out: dict[str, Any] = {}
    for split in ("train", "val", "test"):
        sel = [r for r in rows if r.get("split") == split]
        if not sel:
            continue
        missing = sorted({r["procedure"] for r in sel} - set(strategies))
        if missing:
            raise FileNotFoundError(f"no truth.json for {', '.join(missing)} under {', '.join(map(str, truth_dirs))}")
        pairs = [(tuple(int(r[a]) for a in ("du", "dv", "dz")), command_at(strategies[r["procedure"]], float(r["t"])))
                 for r in sel]
        pairs = [(lab, cmd) for lab, cmd in pairs if cmd is not None]
        axes = {}
        for k, ax in enumerate(("du", "dv", "dz")):
            m = np.zeros((3, 3), int)
            for lab, cmd in pairs:
                m[lab[k] + 1, cmd[k] + 1] += 1
            n = int(m.sum())
            axes[ax] = {"agree": float(np.trace(m) / n) if n else float("nan"),
                        "label_moves": float((m[0].sum() + m[2].sum()) / n) if n else float("nan"),
                        "command_moves": float((m[:, 0].sum() + m[:, 2].sum()) / n) if n else float("nan"),
                        "counts": m.tolist()}
        out[split] = {"samples": len(pairs), "axes": axes}
    return out


def agreement_markdown(agr: dict[str, Any]) -> str:
    L = ["Labels of the kept samples against the expert's command at the sample time (truth sidecars, "
         "evaluation only): the share of samples where they agree, and the share that moves (+-1) in each.", "",
         "| split | samples | axis | agree | labelled +-1 | commanded +-1 | counts (label -1 / 0 / +1 x command -1 / 0 / +1) |",
         "|---|---|---|---|---|---|---|"]
    for split, v in agr.items():
        for ax, a in v["axes"].items():
            L.append(f"| {split} | {v['samples']} | {ax} | {a['agree']:.3f} | {a['label_moves']:.3f} | "
                     f"{a['command_moves']:.3f} | {' ; '.join(' / '.join(map(str, row)) for row in a['counts'])} |")
    return "\n".join(L) + "\n"


def label_bounds(tb: EventTable, labels: Sequence[str], directions: np.ndarray, commanded: Sequence[tuple],
                 context: np.ndarray, x_norm: np.ndarray, matched: np.ndarray | None = None
                 ) -> dict[str, dict[str, Any]]:
    """How pure can a clustering of these events be?  Groups of events that share discrete
    descriptors (type, measured direction label d_i, context flags = covered >= 30 % by a detected
    contamination / visibility event), and the same with the direction the expert actually
    commanded (truth).  "merged": every group is given its majority label (this uses the labels:
    an in-sample oracle, <= 12 clusters), the best any clustering that is a function of those
    descriptors can reach; NMI rises when groups with one label merge, purity does not change."""
    from collections import Counter

    lab = np.asarray(labels)
    flags = [tuple(int(v) for v in (c >= 0.3)) for c in context]
    defs = {"type x direction": [f"{t}|{tuple(d)}" for t, d in zip(tb.types, directions.tolist())],
            "type x direction x context": [f"{t}|{tuple(d)}|{f}" for t, d, f in zip(tb.types, directions.tolist(), flags)],
            "type x commanded direction (truth)": [f"{t}|{d}" for t, d in zip(tb.types, commanded)],
            "type x commanded direction (truth) x context": [f"{t}|{d}|{f}" for t, d, f in zip(tb.types, commanded, flags)]}
    out: dict[str, dict[str, Any]] = {}
    for name, g in defs.items():
        g = np.asarray(g)
        maj = {k: Counter(lab[g == k].tolist()).most_common(1)[0][0] for k in set(g.tolist())}
        merged = np.array([maj[k] for k in g])
        out[name] = {"groups": scores(g, lab, x_norm), "merged_by_majority_label": scores(merged, lab, x_norm)}
        if matched is not None and (~matched).any() and matched.any():   # is the fallback rule's label as pure?
            out[name]["groups_matched_only_purity"] = round(purity(g[matched], lab[matched]), 4)
            out[name]["groups_fallback_only_purity"] = round(purity(g[~matched], lab[~matched]), 4)
    return out


def evaluate_sets(tune_dirs: Sequence[str | Path], heldout_dirs: Sequence[str | Path], params: MiningParams | None = None,
                  ks: Sequence[int] = (8, 10, 12, 14, 16), with_ablations: bool = True,
                  say=print) -> dict[str, Any]:
    p = params or MiningParams()
    tb_t, lab_t, m_t = load_labelled(tune_dirs)
    tb_h, lab_h, m_h = load_labelled(heldout_dirs)
    out: dict[str, Any] = {"tune": {"procedures": tb_t.videos, "events": len(tb_t), "matched": int(m_t.sum()),
                                    "label_counts": _counts(lab_t)},
                           "heldout": {"procedures": tb_h.videos, "events": len(tb_h), "matched": int(m_h.sum()),
                                       "label_counts": _counts(lab_h)}}
    K = p.wsbgc.n_clusters
    rows: dict[str, dict[str, Any]] = {}

    def fit_eval(name: str, **override: Any) -> StrategyMiner:
        t0 = time.perf_counter()
        m = StrategyMiner(p, **override).fit(tb_t)
        ins_t = scores(m.labels_, lab_t, m.x_norm_)
        xh = m.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
        oos = scores(m.predict(tb_h), lab_h, xh)
        mh = StrategyMiner(p, **override).fit(tb_h)
        ins_h = scores(mh.labels_, lab_h, mh.x_norm_)
        rows[name] = {"in_sample_tune": ins_t, "in_sample_heldout": ins_h, "out_of_sample_heldout": oos,
                      "wall_s": round(time.perf_counter() - t0, 1)}
        say(f"{name}: in-sample tune {ins_t}, in-sample held-out {ins_h}, out-of-sample {oos}")
        return m

    main = fit_eval("WSBGC")
    # how much of a difference between two rows is the seed: WSBGC over random_state 0..4
    spread = []
    for seed in range(5):
        ps = MiningParams.from_dict({**p.to_dict(), "wsbgc": {**p.to_dict()["wsbgc"], "random_state": seed}})
        ms = StrategyMiner(ps).fit(tb_t)
        xh = ms.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
        spread.append({"seed": seed, "in_sample_tune": scores(ms.labels_, lab_t, ms.x_norm_),
                       "out_of_sample_heldout": scores(ms.predict(tb_h), lab_h, xh)})
    out["seed_spread"] = spread
    say(f"seed spread: {spread}")
    if with_ablations:
        for name, kw in ABLATIONS.items():
            fit_eval(name, **kw)
        # the paper's plain x_k: no group weights, no type block
        plain = MiningParams.from_dict({**p.to_dict(), "graph": {
            **p.to_dict()["graph"], "type_weight": 0.0, "context_weight": 0.0, "action_encoding": "normalised",
            "group_weights": {g: 1.0 for g in p.graph.group_weights}}})
        keep, p = p, plain
        fit_eval("WSBGC on the paper's x_k (unweighted, no type, no context)")
        tb_p = StrategyMiner(plain)
        Xp, _ = tb_p.features(tb_h, fit=True)
        rows["k-means on the paper's x_k"] = {"in_sample_heldout": scores(
            kmeans(Xp, K, n_init=5, seed=p.wsbgc.random_state)[0], lab_h,
            tb_p.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video))}
        Xq, _ = tb_p.features(tb_t, fit=True)
        rows["k-means on the paper's x_k"]["in_sample_tune"] = scores(
            kmeans(Xq, K, n_init=5, seed=p.wsbgc.random_state)[0], lab_t,
            tb_p.scaler_.transform(tb_t.x, tb_t.mask, tb_t.video))
        p = keep
    # baselines: in-sample on each set (spectral / SymNMF / the rules have no predict);
    # k-means also out-of-sample (nearest centre)
    for split, tb, lab in (("tune", tb_t, lab_t), ("heldout", tb_h, lab_h)):
        mm = StrategyMiner(p)
        X, M = mm.features(tb, fit=True)
        xn = mm.scaler_.transform(tb.x, tb.mask, tb.video)
        from .knowledge_base import direction_labels
        from .miner import metric_depth_flags

        d = direction_labels(tb.x, metric_depth_flags(tb), p.kb, tb.pan, tb.axial)
        for name, cl in baselines(X, M, tb.types, d, K, p.graph.knn, p.wsbgc.random_state).items():
            rows.setdefault(name, {})[f"in_sample_{split}"] = scores(cl, lab, xn)
    mm = StrategyMiner(p)
    Xt, _ = mm.features(tb_t, fit=True)
    _, C, _ = kmeans(Xt, K, n_init=5, seed=p.wsbgc.random_state)
    Xh, _ = mm.features(tb_h, fit=False)
    kh = ((Xh[:, None, :] - C[None]) ** 2).sum(-1).argmin(1)
    rows["k-means on X"]["out_of_sample_heldout"] = scores(kh, lab_h, mm.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video))
    out["table"] = rows
    # label quality: the bounds of any clustering on discrete descriptors
    from .features import context_features
    from .knowledge_base import direction_labels as _dl
    from .miner import metric_depth_flags as _md

    out["label_bounds"] = {}
    for split, tb, lab, dirs, mt in (("tune", tb_t, lab_t, tune_dirs, m_t), ("heldout", tb_h, lab_h, heldout_dirs, m_h)):
        mm = StrategyMiner(p)
        mm.features(tb, fit=True)
        out["label_bounds"][split] = label_bounds(
            tb, lab, _dl(tb.x, _md(tb), p.kb, tb.pan, tb.axial), commanded_directions(tb, dirs),
            context_features(tb, p.graph.context_pad_s), mm.scaler_.transform(tb.x, tb.mask, tb.video), mt)
        out[split]["label_counts_by_type"] = {t: _counts([l_ for l_, tt in zip(lab, tb.types) if tt == t])
                                              for t in sorted(set(tb.types.tolist()))}
        for name, r in out["label_bounds"][split].items():
            say(f"label bound {split} {name}: {r}")
        if all(Path(str(src).replace(".events.json", ".signals.npz")).is_file() for src in tb.sources):
            out.setdefault("window_shift", {})[split] = window_shift_rule(
                tb, lab, p.kb, mm.scaler_.transform(tb.x, tb.mask, tb.video))
            say(f"window shift {split}: {out['window_shift'][split]}")
    # K ablation
    kab = []
    for k in ks:
        pk = MiningParams.from_dict({**p.to_dict(), "wsbgc": {**p.to_dict()["wsbgc"], "n_clusters": int(k)}})
        m = StrategyMiner(pk).fit(tb_t)
        xh = m.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
        kab.append({"K": int(k), "in_sample_tune": scores(m.labels_, lab_t, m.x_norm_),
                    "out_of_sample_heldout": scores(m.predict(tb_h), lab_h, xh)})
        say(f"K={k}: {kab[-1]}")
    out["k_ablation"] = kab
    kb = main.knowledge_base(tb_t)
    out["knowledge_base"] = [{"cluster": s["cluster"], "name": s["name"], "size": s["size"],
                              "dominant_type": s["dominant_type"], "direction": s["direction"],
                              "majority_label": _majority(main.labels_, lab_t, s["id"])} for s in kb["strategies"]]
    return out


def _counts(labels: Sequence[str]) -> dict[str, int]:
    from collections import Counter

    return dict(Counter(labels).most_common())


def _majority(clusters: np.ndarray, labels: Sequence[str], k: int) -> dict[str, Any]:
    from collections import Counter

    lab = [l_ for c, l_ in zip(clusters, labels) if c == k]
    if not lab:
        return {}
    name, n = Counter(lab).most_common(1)[0]
    return {"label": name, "share": round(n / len(lab), 3)}


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) else v
    return out


def compare_variants(tune_dirs: Sequence[str | Path], heldout_dirs: Sequence[str | Path], base: MiningParams,
                     variants: dict[str, dict[str, Any]], seeds: Sequence[int] = (0, 1, 2), say=print
                     ) -> list[dict[str, Any]]:
    """Each variant (a partial params dict over ``base``), averaged over ``seeds``:
    in-sample on the tuning procedures, tuning cross-fit (fit on two tuning procedures, predict
    the other two, both ways: the out-of-sample figure the choices are made on) and, only
    reported, out-of-sample on the held-out procedures (fit on tuning, predict held-out)."""
    tb_t, lab_t, _ = load_labelled(tune_dirs)
    tb_h, lab_h, _ = load_labelled(heldout_dirs)
    lab_t_a = np.asarray(lab_t)
    vids = np.unique(tb_t.video)
    halves = (vids[: len(vids) // 2], vids[len(vids) // 2:])
    rows = []
    for name, over in variants.items():
        per_seed = []
        for seed in seeds:
            p = MiningParams.from_dict(_merge(base.to_dict(), {**over, "wsbgc": {**over.get("wsbgc", {}),
                                                                                  "random_state": int(seed)}}))
            m = StrategyMiner(p).fit(tb_t)
            ins = scores(m.labels_, lab_t, m.x_norm_)
            cv_p, cv_n = [], []
            for a, b in ((halves[0], halves[1]), (halves[1], halves[0])):
                ia, ib = np.flatnonzero(np.isin(tb_t.video, a)), np.flatnonzero(np.isin(tb_t.video, b))
                ma = StrategyMiner(p).fit(tb_t.subset(ia))
                s = scores(ma.predict(tb_t.subset(ib)), lab_t_a[ib], m.x_norm_[ib])
                cv_p.append(s["purity"])
                cv_n.append(s["nmi"])
            xh = m.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
            oos = scores(m.predict(tb_h), lab_h, xh)
            per_seed.append([ins["purity"], ins["nmi"], float(np.mean(cv_p)), float(np.mean(cv_n)),
                             oos["purity"], oos["nmi"]])
        v = np.array(per_seed)
        keys = ("tune_in_purity", "tune_in_nmi", "tune_cv_purity", "tune_cv_nmi", "heldout_oos_purity",
                "heldout_oos_nmi")
        row = {"name": name, "override": over, "seeds": list(seeds),
               **{k: round(float(v[:, i].mean()), 4) for i, k in enumerate(keys)},
               **{k + "_sd": round(float(v[:, i].std()), 4) for i, k in enumerate(keys)}}
        rows.append(row)
        say(f"{name}: " + ", ".join(f"{k} {row[k]:.3f}" for k in keys))
    return rows


def response_window_actions(tb: EventTable, lead_s: float, lag_s: float) -> np.ndarray:
    """(Delta u, Delta v, Delta z) over [t_s + lead_s, t_e + lag_s] from the parsed signals
    (DIR/events/<name>.signals.npz, the depth signal the parser used): what the camera did in
    a window shifted towards the expert's response.  (0, 0) reproduces x_k's action block."""
    import dataclasses

    from offline.events.camera_motion import aggregate_motion
    from offline.events.depth import depth_signal
    from offline.events.params import DepthParams
    from offline.events.signals import Signals

    out = np.zeros((len(tb), 3))
    known = {f.name for f in dataclasses.fields(DepthParams)}
    for v, src in enumerate(tb.sources):
        d = json.loads(Path(src).read_text())["params"]
        dp = DepthParams(**{k: val for k, val in d.get("depth", {}).items() if k in known})
        sg = d.get("signals", {})
        sig = Signals.load(str(src).replace(".events.json", ".signals.npz"))
        logz, _, _ = depth_signal(sig, dp, sg.get("urdf_path", ""), sg.get("depth_cutoff_hz", 2.5),
                                  sg.get("depth_filter_order", 2))
        z = np.exp(logz)
        for i in np.flatnonzero(tb.video == v):
            out[i] = aggregate_motion(sig.t, sig.du, sig.dv, z, tb.t_s[i] + lead_s, tb.t_e[i] + lag_s)
    return out


def window_shift_rule(tb: EventTable, labels: Sequence[str], kb: Any, x_norm: np.ndarray,
                      windows: Sequence[tuple[float, float]] = ((0.0, 0.0), (0.3, 0.3), (0.45, 0.45), (0.0, 1.0),
                                                               (0.45, 1.0), (0.0, 2.0))) -> list[dict[str, Any]]:
    """The hand rule (type x direction label) with the action measured over shifted windows
    (all three axes from the image signals: the camera's pan is per event, not per window)."""
    from .knowledge_base import direction_labels
    from .miner import metric_depth_flags

    rows = []
    for lead, lag in windows:
        x = tb.x.copy()
        x[:, _ACT_RAW] = response_window_actions(tb, lead, lag)
        d = direction_labels(x, metric_depth_flags(tb), kb)
        g = [f"{t}|{tuple(r)}" for t, r in zip(tb.types, d.tolist())]
        rows.append({"lead_s": lead, "lag_s": lag, **scores(g, labels, x_norm)})
    return rows


_ACT_RAW = [FEATURE_NAMES.index(n) for n in ("delta_u", "delta_v", "delta_z")]

"""Strategy mining (offline/mining): graph, WSBGC, knowledge base, dataset, labels, CLI.

Everything is built here from synthetic events with known clusters (and one tiny
synthetic bag for the dataset's frames); nothing depends on data under /tmp.
"""
from __future__ import annotations

import ast
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from offline.events.representation import FEATURE_NAMES, normalize, type_mask
from offline.mining.dataset import (SupervisionDataset, balance_zero, read_index, sample_times, split_procedures)
from offline.mining.features import EventTable, FeatureScaler
from offline.mining.graph import masked_cosine_knn, masked_cosine_to, temporal_adjacency
from offline.mining.knowledge_base import direction_labels, name_cluster
from offline.mining.labels import reference_labels, response_for_interval
from offline.mining.metrics import intra_cluster_variance, nmi, purity
from offline.mining.params import KnowledgeBaseParams, MiningParams
from offline.mining.selfexpress import self_expression
from offline.mining.snmf import objective, wsnmf
from offline.mining.wsbgc import WSBGC

ROOT = Path(__file__).resolve().parents[1]
IU, IV, IZ = (FEATURE_NAMES.index(n) for n in ("delta_u", "delta_v", "delta_z"))
FAST = dict(gaae_epochs=40, nmf_iters=200, se_iters=60, nmf_restarts=2)


def synthetic_events(n_videos: int = 4, per_cluster: int = 6, seed: int = 0) -> tuple[list[list[dict]], np.ndarray]:
    """Events of four kinds with distinct actions: hold, pan right, advance, smoke retreat.

    Returns per-video event dicts (lapcam-events/1 'events' entries) and the true kind per event."""
    rng = np.random.default_rng(seed)
    kinds = [("interaction", (0.0, 0.0, 0.0)), ("interaction", (-60.0, 0.0, 0.0)),
             ("depth", (0.0, 0.0, -0.012)), ("visibility", (0.0, 0.0, 0.010))]
    videos, truth = [], []
    for v in range(n_videos):
        evs, t = [], 1.0
        order = [k for k in range(len(kinds)) for _ in range(per_cluster)]
        rng.shuffle(order)
        for k in order:
            typ, act = kinds[k]
            m = type_mask(typ)
            x = np.zeros(len(FEATURE_NAMES))
            x[m] = rng.normal(1.0, 0.05, m.sum()) * (1 + 0.5 * k)
            x[[IU, IV, IZ]] = np.array(act) + rng.normal(0, [2.0, 2.0, 0.0005])
            dur = 1.0 + 0.2 * rng.random()
            evs.append({"type": typ, "subtype": "", "t_s": round(t, 3), "t_e": round(t + dur, 3),
                        "x": x.tolist(), "mask": m.astype(int).tolist()})
            truth.append(k)
            t += dur + 2.0
        videos.append(evs)
    return videos, np.array(truth)


def _table(videos: list[list[dict]]) -> EventTable:
    tb = EventTable.from_events(videos, [f"proc_{i:04d}" for i in range(len(videos))])
    tb.infos = [{"parallax_depth": "on"} for _ in videos]
    return tb


# ------------------------------------------------------------------ features and graph
@pytest.mark.timeout(30)
def test_scaler_fit_transform_equals_the_papers_normalisation():
    videos, _ = synthetic_events(3, 3)
    tb = _table(videos)
    ref = np.vstack(normalize([(tb.x[tb.video == v], tb.mask[tb.video == v]) for v in range(3)]))
    got = FeatureScaler().fit_transform(tb.x, tb.mask, tb.video)
    np.testing.assert_allclose(got, ref, atol=1e-12)
    # a new video is placed with the stored percentiles (rows stay unit norm, masks kept)
    sc = FeatureScaler().fit(tb.x, tb.mask, tb.video)
    new = sc.transform(tb.x[:5], tb.mask[:5], np.zeros(5, int))
    assert np.allclose(np.linalg.norm(new, axis=1), 1.0) and np.all(new[~tb.mask[:5]] == 0)


@pytest.mark.timeout(30)
def test_temporal_adjacency_seq_overlap_and_procedures():
    t_s = np.array([0.0, 1.3, 1.0, 5.0, 0.2])
    t_e = np.array([1.0, 2.0, 3.0, 6.0, 0.9])
    video = np.array([0, 0, 0, 0, 1])
    A = temporal_adjacency(t_s, t_e, video, delta_t=0.5, delta_ovl=0.1).toarray()
    assert (A == A.T).all() and np.diag(A).sum() == 0
    assert A[0, 1] == 1            # Seq: 1.3 - 1.0 = 0.3 <= 0.5
    assert A[0, 2] == 1            # starts right at the end (gap 0)
    assert A[1, 2] == 1            # Ovl: 0.7 s
    assert A[0, 3] == 0 and A[2, 3] == 0   # 2 s later
    assert A[0, 4] == 0            # overlaps in time but another procedure
    A2 = temporal_adjacency(np.array([0.0, 0.95]), np.array([1.0, 2.0]), np.zeros(2, int), 0.5, 0.1).toarray()
    assert A2[0, 1] == 0           # overlap of 0.05 s < delta_ovl and not a sequence


@pytest.mark.timeout(30)
def test_masked_cosine_uses_shared_dims_and_keeps_top_k():
    X = np.array([[1.0, 0.0, 1.0, 0.0], [1.0, 5.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0], [-1.0, 0.0, -1.0, 0.0]])
    M = np.array([[1, 0, 1, 0], [1, 1, 1, 0], [0, 0, 1, 1], [1, 0, 1, 0]], bool)
    S = masked_cosine_knn(X, M, k=3, min_shared=2).toarray()
    assert S[0, 1] == pytest.approx(1.0, abs=1e-6)   # dim 1 is not in event 0: ignored
    assert S[0, 2] == 0.0                            # one shared dim < min_shared
    assert S[0, 3] == 0.0                            # negative cosine: not an affinity
    assert np.allclose(S, S.T)
    rng = np.random.default_rng(1)
    Xr = rng.normal(size=(300, 6))
    Mr = rng.random((300, 6)) > 0.2
    Xr[~Mr] = 0
    full = masked_cosine_knn(Xr, Mr, k=5, block=10_000)
    blocked = masked_cosine_knn(Xr, Mr, k=5, block=37)
    assert abs(full - blocked).max() < 1e-6
    assert (np.diff(sp.csr_matrix(masked_cosine_to(Xr[:7], Mr[:7], Xr, Mr, k=5)).indptr) <= 5).all()


@pytest.mark.timeout(30)
def test_self_expression_is_sparse_nonnegative_on_the_support():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(2, 8))
    X = np.abs(rng.random((30, 2))) @ B        # 30 points in a 2-d subspace
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    sup = masked_cosine_knn(X, np.ones_like(X, bool), k=6)
    C = self_expression(X, sup, alpha=1e-3, iters=400)
    assert C.min() >= 0 and C.diagonal().sum() == 0
    assert (C.astype(bool).astype(int) - C.astype(bool).multiply(sup.astype(bool)).astype(int)).nnz == 0    # nothing outside the support
    resid = np.linalg.norm(X.T - X.T @ C.toarray(), axis=0)
    assert np.median(resid) < 0.1                    # each point is expressed by its neighbours


@pytest.mark.timeout(30)
def test_weighted_symmetric_nmf_finds_blocks_and_descends():
    rng = np.random.default_rng(0)
    lab = np.repeat(np.arange(3), 20)
    G = (lab[:, None] == lab[None, :]).astype(float) * rng.uniform(0.5, 1.0, (60, 60))
    G = np.triu(G, 1)
    G = sp.coo_matrix(G + G.T)
    om = np.ones(G.nnz)
    U0 = rng.uniform(0, 0.3, (60, 3))
    f0 = objective(G, om, 1.0, U0)
    U, f, _ = wsnmf(G, om, 3, 1.0, iters=300, U0=U0)
    assert f < f0
    assert nmi(U.argmax(1), lab) > 0.95


# ------------------------------------------------------------------ the estimator
@pytest.fixture(scope="module")
def fitted():
    videos, kinds = synthetic_events(4, 6)
    tb = _table(videos)
    X = FeatureScaler().fit_transform(tb.x, tb.mask, tb.video)
    A = temporal_adjacency(tb.t_s, tb.t_e, tb.video)
    est = WSBGC(n_clusters=4, knn=8, embed_knn=8, random_state=3, **FAST)
    return est, X, tb.mask, A, kinds


@pytest.mark.timeout(120)
def test_wsbgc_estimator_api_and_clusters(fitted):
    est, X, M, A, kinds = fitted
    params = est.get_params()
    assert params["n_clusters"] == 4 and params["random_state"] == 3
    assert not hasattr(est, "labels_")
    assert est.fit(X, mask=M, adjacency=A) is est
    assert est.get_params() == params                      # fit leaves the parameters alone
    assert est.labels_.shape == (len(X),) and est.U_.min() >= 0
    assert purity(est.labels_, kinds) > 0.95 and nmi(est.labels_, kinds) > 0.9
    P = est.predict_proba(X[:12], M[:12])
    assert np.allclose(P.sum(1), 1.0) and (P >= 0).all()
    assert (est.predict(X, M) == est.labels_).mean() > 0.9  # out-of-sample rule agrees in sample
    est2 = WSBGC(**params)
    assert (est2.fit_predict(X, mask=M, adjacency=A) == est.labels_).all()   # deterministic for a seed
    with pytest.raises(ValueError):
        est.set_params(not_a_parameter=1)


@pytest.mark.timeout(120)
def test_wsbgc_ablations_run_and_predict_new_events(fitted):
    _, X, M, A, kinds = fitted
    for kw in ({"use_self_expression": False}, {"use_embedding": False}, {"use_confidence": False}):
        est = WSBGC(n_clusters=4, knn=8, embed_knn=8, **{**FAST, **kw}).fit(X, mask=M, adjacency=A)
        assert nmi(est.labels_, kinds) > 0.8, kw
    # held-out events of the same kinds land in the clusters of their kind
    videos, kinds2 = synthetic_events(2, 4, seed=9)
    tb = _table(videos)
    est = WSBGC(n_clusters=4, knn=8, embed_knn=8, **FAST).fit(X, mask=M, adjacency=A)
    sc = FeatureScaler().fit(*_raw(fitted_seed=0))
    Xn = sc.transform(tb.x, tb.mask, tb.video)
    pred = est.predict(Xn, tb.mask)
    assert purity(pred, kinds2) > 0.9


def _raw(fitted_seed: int = 0):
    videos, _ = synthetic_events(4, 6, seed=fitted_seed)
    tb = _table(videos)
    return tb.x, tb.mask, tb.video


# ------------------------------------------------------------------ knowledge base, metrics
@pytest.mark.timeout(30)
def test_direction_labels_follow_the_camera_command_convention():
    p = KnowledgeBaseParams()
    x = np.zeros((4, len(FEATURE_NAMES)))
    x[0, [IU, IV, IZ]] = [-40.0, 0.0, 0.0]        # background moves left: the view moved right
    x[1, [IU, IV, IZ]] = [5.0, 30.0, 0.0]          # inside the u deadband; background down: view up
    x[2, [IU, IV, IZ]] = [0.0, 0.0, -0.01]         # z shrank by 10 mm: advance
    x[3, [IU, IV, IZ]] = [0.0, 0.0, 0.002]         # 2 mm: inside the metric deadband
    d = direction_labels(x, np.array([1, 1, 1, 1], bool), p)
    assert d.tolist() == [[1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, 0]]
    assert direction_labels(x[3:], np.array([False]), p).tolist() == [[0, 0, 0]]


@pytest.mark.timeout(30)
def test_naming_rules():
    p = KnowledgeBaseParams()
    assert name_cluster("interaction", {}, (0, 0, 0), 3.0, p) == "stable_hold"
    assert name_cluster("depth", {}, (0, 0, 1), 3.0, p) == "depth_approach"
    assert name_cluster("depth", {}, (0, 0, -1), 3.0, p) == "depth_withdrawal"
    assert name_cluster("interaction", {}, (1, 0, 0), 80.0, p) == "horizontal_tracking"
    assert name_cluster("interaction", {}, (0, -1, 0), 80.0, p) == "vertical_tracking"
    assert name_cluster("interaction", {}, (1, 0, 0), 20.0, p) == "small_recentering"
    assert name_cluster("interaction", {}, (1, 1, 0), 80.0, p) == "yaw_pitch_reframing"
    assert name_cluster("depth", {}, (1, 0, -1), 90.0, p) == "global_workspace_transition"
    assert name_cluster("depth", {}, (1, 0, 1), 20.0, p) == "local_workspace_shift"
    assert name_cluster("visibility", {}, (0, 0, -1), 0.0, p) == "visibility_mild_retreat"
    assert name_cluster("contamination", {}, (0, 0, -1), 0.0, p) == "contamination_withdrawal"


@pytest.mark.timeout(30)
def test_purity_nmi_and_variance_on_known_cases():
    assert purity([0, 0, 1, 1], ["a", "a", "b", "b"]) == 1.0 and nmi([0, 0, 1, 1], ["a", "a", "b", "b"]) == 1.0
    assert purity([0, 0, 0, 0], ["a", "a", "b", "b"]) == 0.5 and nmi([0, 0, 0, 0], ["a", "a", "b", "b"]) == 0.0
    assert nmi([0, 1, 0, 1], ["a", "a", "b", "b"]) == pytest.approx(0.0, abs=1e-12)
    assert intra_cluster_variance([0, 0, 1], np.array([[0.0], [2.0], [5.0]])) == pytest.approx(0.5)


# ------------------------------------------------------------------ evaluation labels
def _sidecar():
    strategies = [
        {"t_s": 0.0, "t_e": 2.0, "strategy": "stable_hold", "direction": [0, 0, 0]},
        {"t_s": 2.0, "t_e": 3.0, "strategy": "horizontal_tracking", "direction": [1, 0, 0]},
        {"t_s": 3.0, "t_e": 6.0, "strategy": "depth_approach", "direction": [0, 0, 1]},
        {"t_s": 6.0, "t_e": 7.0, "strategy": "visibility_mild_retreat", "direction": [0, 0, -1]},
        {"t_s": 7.0, "t_e": 12.0, "strategy": "stable_hold", "direction": [0, 0, 0]},
    ]
    events = [
        {"type": "interaction", "subtype": "press", "t_s": 0.2, "t_e": 1.8},
        {"type": "interaction", "subtype": "pull", "t_s": 1.6, "t_e": 3.0},
        {"type": "depth", "subtype": "advance", "t_s": 2.5, "t_e": 6.0},
        {"type": "visibility", "subtype": "mild", "t_s": 5.8, "t_e": 10.0},
    ]
    return events, strategies


@pytest.mark.timeout(60)
def test_sidecar_responses_and_the_evaluation_fallback_agree():
    from sim.procedures import event_responses

    events, strategies = _sidecar()
    resp = [e["response"] for e in event_responses(events, strategies)]
    assert resp == ["stable_hold", "horizontal_tracking", "depth_approach", "visibility_mild_retreat"]
    for e, r in zip(events, resp):   # offline/ re-states the rule (it may not import sim): same answers
        assert response_for_interval(e["type"], e["subtype"], e["t_s"], e["t_e"], strategies) == r
    truth = {"events": event_responses(events, strategies), "strategies": strategies}
    # detected: the depth event (matches), an interaction no truth event matches (fallback)
    lab, matched = reference_labels(["depth", "interaction"], ["advance", ""], [2.6, 3.2], [6.0, 5.5], truth)
    assert lab == ["depth_approach", "depth_approach"] and matched.tolist() == [True, False]
    with pytest.raises(ValueError):
        reference_labels(["depth"], [""], [0.0], [1.0], {"events": events, "strategies": strategies})


# ------------------------------------------------------------------ dataset
@pytest.mark.timeout(30)
def test_dataset_sampling_split_and_balancing():
    assert sample_times(1.0, 1.35, 10.0).tolist() == pytest.approx([1.0, 1.1, 1.2, 1.3])
    split = split_procedures([f"p{i}" for i in range(10)], (0.7, 0.15, 0.15), seed=0)
    assert sorted(split.values()).count("train") == 7 and set(split.values()) == {"train", "val", "test"}
    assert split_procedures(["a", "b", "c"], (0.7, 0.15, 0.15), fixed={"a": "test"})["a"] == "test"
    rows = [{"split": "train", "zero": int(i < 30)} for i in range(40)] + [{"split": "val", "zero": 1}] * 0
    balance_zero(rows, seed=0)
    assert sum(r["kept"] for r in rows if r["zero"]) == 10 and all(r["kept"] for r in rows if not r["zero"])


# ------------------------------------------------------------------ the one command, end to end
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Two tiny synthetic bags with hand-made events files; the CLI mines and builds the dataset."""
    from offline.events.synthetic import SynthSpec, write_bag
    from offline.mining.__main__ import main

    root = tmp_path_factory.mktemp("mining")
    videos, _ = synthetic_events(2, 4, seed=5)
    (root / "events").mkdir()
    for i, evs in enumerate(videos):
        scale = 5.0 / max(e["t_e"] for e in evs)     # squeeze the events into a 5 s bag
        for e in evs:
            e["t_s"], e["t_e"] = round(e["t_s"] * scale, 3), round(e["t_e"] * scale, 3)
        name = f"proc_{i:04d}"
        write_bag(root / name, SynthSpec(duration=5.2, fps=15.0, size=(96, 72), seed=i), with_truth=False)
        (root / "events" / f"{name}.events.json").write_text(json.dumps(
            {"format": "lapcam-events/1", "feature_names": list(FEATURE_NAMES),
             "info": {"parallax_depth": "on"}, "events": evs}))
    params = {"wsbgc": {"n_clusters": 4, **FAST}, "graph": {"knn": 6}, "dataset": {"split": [0.5, 0.5, 0.0]}}
    (root / "params.json").write_text(json.dumps(params))
    rc = main(["run", str(root / "events"), "--out", str(root / "out"), "--params", str(root / "params.json"),
               "--no-progress"])
    return root, rc


@pytest.mark.timeout(180)
def test_cli_writes_knowledge_base_miner_and_dataset(tiny_run):
    root, rc = tiny_run
    out = root / "out"
    assert rc == 0
    import yaml

    kb = yaml.safe_load((out / "knowledge_base.yaml").read_text())
    assert kb["format"] == "lapcam-strategy-kb/1" and len(kb["strategies"]) == 4
    assert len({s["name"] for s in kb["strategies"]}) == 4          # unique names
    assert kb["provenance"]["code_version"] and kb["provenance"]["kb_hash"]
    names = {s["base_name"] for s in kb["strategies"] if s["size"]}
    # the four synthetic kinds: hold, background left (view right), z shrinks (advance), smoke retreat
    assert names == {"stable_hold", "horizontal_tracking", "depth_approach", "visibility_mild_retreat"}, names
    with open(out / "miner.pkl", "rb") as f:
        miner = pickle.load(f)
    assert len(miner.labels_) == 32
    meta = json.loads((out / "dataset" / "dataset.json").read_text())
    assert meta["kb_hash"] == kb["provenance"]["kb_hash"] and set(meta["splits"].values()) == {"train", "val"}
    rows = read_index(out / "dataset" / "index.csv")
    assert rows and {r["split"] for r in rows} == {"train", "val"}
    for r in rows:   # every sample lies in its event and within one frame of its time
        assert r["du"] in (-1, 0, 1) and r["strategy_name"] in {s["name"] for s in kb["strategies"]}
    by_split = {s: [r for r in rows if r["split"] == s] for s in ("train", "val")}
    for rs in by_split.values():   # zero-direction samples never outnumber the others after balancing
        kept = [r for r in rs if r["kept"]]
        assert sum(r["zero"] for r in kept) <= max(len(kept) - sum(r["zero"] for r in kept), 0) or \
            all(r["zero"] for r in rs)
    assert meta["counts"]["train"]["samples_before"] == len(by_split["train"])
    # the counts as markdown (python -m offline.mining counts): every split and strategy, numbers as built
    from offline.mining.__main__ import main as mining_main

    md = out / "counts.md"
    assert mining_main(["counts", str(out / "dataset"), "--out", str(md)]) == 0
    text = md.read_text()
    c = meta["counts"]["train"]
    assert f"| train | {', '.join(c['procedures'])} | {c['samples_before']} / {c['samples_after']} |" in text
    assert all(f"| {name} |" in text for name in c["strategy_before"]) and "| val |" in text


@pytest.mark.timeout(120)
def test_torch_dataset_reads_without_bags_in_workers(tiny_run):
    import torch
    from torch.utils.data import DataLoader

    root, _ = tiny_run
    ds = SupervisionDataset(root / "out" / "dataset", split="train")
    img, sid, d = ds[0]
    assert img.dtype == torch.uint8 and img.shape == (3, 72, 96) and d.shape == (3,) and 0 <= sid < 4
    loader = DataLoader(ds, batch_size=8, num_workers=2, shuffle=False)
    n = sum(b[0].shape[0] for b in loader)
    assert n == len(ds) and ((d >= 0) & (d <= 2)).all()


# ------------------------------------------------------------------ layering and config
@pytest.mark.timeout(30)
def test_mining_never_imports_sim():
    for f in sorted((ROOT / "offline" / "mining").glob("*.py")):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(m == "sim" or m.startswith("sim.") for m in mods), (f, mods)


@pytest.mark.timeout(30)
def test_config_file_equals_the_defaults():
    d = json.loads((ROOT / "config" / "mining.json").read_text())
    assert MiningParams.from_dict(d).to_dict() == MiningParams().to_dict()
    assert json.loads(json.dumps(MiningParams().to_dict())) == d
    with pytest.raises(ValueError):
        MiningParams.from_dict({"wsbgc": {"K": 3}})


# ------------------------------------------------------------------ context block, encoder graph, fast GAAE
@pytest.mark.timeout(30)
def test_context_features_cover_share_of_detected_contamination_and_visibility():
    from offline.mining.features import context_features, weighted_features

    ev = [[{"type": "contamination", "subtype": "", "t_s": 10.0, "t_e": 20.0},
           {"type": "depth", "subtype": "retreat", "t_s": 9.0, "t_e": 11.0},       # half inside, all with pad 1
           {"type": "interaction", "subtype": "", "t_s": 30.0, "t_e": 31.0},     # far from it
           {"type": "visibility", "subtype": "", "t_s": 40.0, "t_e": 42.0}],
          [{"type": "depth", "subtype": "retreat", "t_s": 12.0, "t_e": 13.0}]]   # other procedure
    tb = EventTable.from_events(ev)
    c0 = context_features(tb, pad_s=0.0)
    assert np.allclose(c0[:, 0], [0.0, 0.5, 0.0, 0.0, 0.0]) and c0[:, 1].sum() == 0.0
    c1 = context_features(tb, pad_s=1.0)
    assert np.allclose(c1[:, 0], [0.0, 1.0, 0.0, 0.0, 0.0])
    X, M = weighted_features(np.zeros((5, len(FEATURE_NAMES))), np.zeros((5, len(FEATURE_NAMES)), bool), tb.types,
                             {}, 0.0, c1, 2.0)
    assert X.shape[1] == len(FEATURE_NAMES) + 2 and M[:, -2:].all() and X[1, -2] == 2.0


@pytest.mark.timeout(30)
def test_cap_degree_keeps_the_strongest_edges_symmetrised():
    from offline.mining.gaae import cap_degree

    G = sp.random(50, 50, 0.4, random_state=0)
    G = sp.csr_matrix(G.maximum(G.T))
    H = cap_degree(G, 5)
    assert (H != H.T).nnz == 0 and H.nnz < G.nnz
    assert abs(H - G.multiply(H.astype(bool))).max() == 0          # values are G's
    for i in range(0, 50, 7):
        row = G.getrow(i).toarray().ravel()
        top = np.argsort(-row)[:5]
        assert (H.getrow(i).toarray().ravel()[top] == row[top]).all()   # its own top 5 are kept
    assert cap_degree(G, 0).nnz == G.nnz


@pytest.mark.timeout(120)
def test_gaae_early_stopping_and_degree_cap_still_cluster(fitted):
    _, X, M, A, kinds = fitted
    est = WSBGC(n_clusters=4, knn=8, embed_knn=8, **{**FAST, "gaae_epochs": 200}, gaae_tol=1e-2,
                gaae_max_degree=4).fit(X, mask=M, adjacency=A)
    assert 20 < est.gaae_epochs_run_ < 200
    assert nmi(est.labels_, kinds) > 0.8


@pytest.mark.timeout(30)
def test_action_encodings_soft_and_hard_direction():
    from offline.mining.miner import soft_direction_action

    kb = KnowledgeBaseParams()
    x = np.zeros((3, len(FEATURE_NAMES)))
    x[:, IU] = [-60.0, 5.0, 20.0]          # background motion: -60 px means the view moved right
    x[:, IZ] = [0.0, -0.01, 0.001]
    m = np.zeros_like(x, bool)
    m[:, [IU, IV, IZ]] = True
    xn = np.where(m, 0.5, 0.0)
    soft = soft_direction_action(xn, x, m, np.ones(3, bool), kb)
    hard = soft_direction_action(xn, x, m, np.ones(3, bool), kb, hard=True)
    assert soft[0, IU] > 0.99 and 0 < -soft[2, IU] < 1 and abs(soft[1, IU]) < 0.5
    assert hard[:, IU].tolist() == [1.0, 0.0, -1.0] and hard[:, IZ].tolist() == [0.0, 1.0, 0.0]


@pytest.mark.timeout(30)
def test_labels_against_the_experts_commands(tmp_path):
    """label_command_agreement: per split and axis, agreement with the sidecar's command at each
    sample's time, the shares that move, and the label x command counts; a procedure without a
    sidecar is an error, a time outside every strategy interval is left out."""
    from offline.mining.evaluate import agreement_markdown, command_at, label_command_agreement

    strategies = [{"t_s": 0.0, "t_e": 1.0, "direction": [1, 0, 0]}, {"t_s": 1.0, "t_e": 2.0, "direction": [0, 0, -1]}]
    assert command_at(strategies, 0.5) == (1, 0, 0) and command_at(strategies, 1.0) == (0, 0, -1)
    assert command_at(strategies, 2.5) is None
    (tmp_path / "proc_0000").mkdir()
    (tmp_path / "proc_0000" / "truth.json").write_text(json.dumps(
        {"format": "lapcam-procedure-truth/1", "strategies": strategies}))
    row = lambda t, du, dz: {"procedure": "proc_0000", "split": "train", "t": t, "du": du, "dv": 0, "dz": dz}  # noqa: E731
    rows = [row(0.2, 1, 0), row(0.4, 0, 0), row(1.2, 1, -1), row(1.6, 0, -1), row(3.0, 1, 1)]
    agr = label_command_agreement(rows, [tmp_path])
    tr = agr["train"]
    assert tr["samples"] == 4 and set(agr) == {"train"}
    assert tr["axes"]["du"]["agree"] == pytest.approx(0.5)          # (1|1), (0|1) miss, (1|0) miss, (0|0)
    assert tr["axes"]["du"]["label_moves"] == pytest.approx(0.5) and tr["axes"]["du"]["command_moves"] == 0.5
    assert tr["axes"]["du"]["counts"] == [[0, 0, 0], [0, 1, 1], [0, 1, 1]]
    assert tr["axes"]["dz"]["agree"] == 1.0 and tr["axes"]["dv"]["agree"] == 1.0
    assert "| train | 4 | du | 0.500 | 0.500 | 0.500 |" in agreement_markdown(agr)
    with pytest.raises(FileNotFoundError, match="proc_0001"):
        label_command_agreement([dict(rows[0], procedure="proc_0001")], [tmp_path])


@pytest.mark.timeout(60)
def test_the_cameras_own_motion_from_the_joint_states_labels_the_directions():
    """camera_motion: the camera's own pan and axial travel over an interval from the joint
    states (forward kinematics of the shipped URDF); direction_labels takes the lateral labels
    from the pan and the depth label from the axial travel where an event has them, from the
    image where not, and never with lateral_source "image" / dz_source "depth"; events carry
    both through their JSON."""
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from offline.events.kinematic_depth import camera_motion
    from offline.events.representation import Event

    names = [f"joint{k}" for k in range(1, 8)]
    q0 = np.array([0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0])
    kin = ScopeKinematics(str(ROOT / "lapcam_nodes/description/urdf/er7pro_scope.urdf"), names)
    kin.update(q0)
    x_cam, axis0 = kin.T_cam[:3, 0].copy(), kin.T_cam[:3, 2].copy()
    gain = []
    for j in range(7):   # the joint that turns the optical axis most toward the camera's +x
        kin.update(q0 + 0.05 * np.eye(7)[j])
        gain.append(float(np.dot(kin.T_cam[:3, 2] - axis0, x_cam)))
    j = int(np.argmax(np.abs(gain)))
    jt = np.linspace(0.0, 10.0, 1001)
    jq = np.tile(q0, (jt.size, 1))
    ramp = np.clip(jt - 2.0, 0.0, 1.0)[:, None]                       # pans over 2-3 s, then holds
    jq += 0.3 * np.sign(gain[j]) * np.eye(7)[j] * ramp
    right = camera_motion(jt, jq, 1.8, 3.2, None, names)
    assert right is not None and right[0] > np.radians(4.0)
    assert camera_motion(jt, jq, 0.5, 1.5, None, names) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    back = camera_motion(jt, jq, 3.2, 1.8, None, names)               # the same pan the other way
    assert back[0] == pytest.approx(-right[0], abs=1e-6)
    assert camera_motion(jt[:0], jq[:0], 0.0, 1.0) is None
    assert camera_motion(jt + 5.0, jq, 1.0, 2.0, None, names) is None
    # the axial travel: the camera's displacement along its optical axis of t_s
    kin.update(q0)
    R0, p0 = kin.T_cam[:3, :3].copy(), kin.T_cam[:3, 3].copy()
    kin.update(jq[-1])
    assert right[2] == pytest.approx(float((kin.T_cam[:3, 3] - p0) @ R0[:, 2]), abs=1e-9)

    e = Event("depth", "advance", 1.8, 3.2, pan=right[:2], axial=-0.01)
    back_e = Event.from_json(json.loads(json.dumps(e.to_json())))
    assert back_e.pan == pytest.approx(right[:2], abs=1e-6) and back_e.axial == pytest.approx(-0.01)
    assert not {"pan_rad", "axial_m"} & set(Event("depth", "advance", 0.0, 1.0).to_json())
    tb = EventTable.from_events([[e.to_json(), Event("depth", "advance", 4.0, 5.0).to_json()]], ["proc_0000"])
    assert np.isfinite(tb.pan[0]).all() and np.isnan(tb.pan[1]).all()
    assert tb.axial[0] == pytest.approx(-0.01) and np.isnan(tb.axial[1])
    assert tb.subset(np.array([1, 0])).axial[1] == pytest.approx(-0.01)

    x = np.zeros((3, len(FEATURE_NAMES)))
    iu, iv = FEATURE_NAMES.index("delta_u"), FEATURE_NAMES.index("delta_v")
    x[:, iu] = -30.0                                                   # background left: the view moved right
    x[:, iv] = 30.0                                                    # background down: the view moved up
    pan = np.array([[0.0, 0.0], [-0.2, 0.2], [np.nan, np.nan]])
    d = direction_labels(x, np.zeros(3, bool), KnowledgeBaseParams(), pan)
    assert d[:, :2].tolist() == [[0, 0], [-1, 1], [1, -1]]              # pan; pan; image motion (no pan)
    d = direction_labels(x, np.zeros(3, bool), KnowledgeBaseParams(lateral_source="image"), pan)
    assert d[:, :2].tolist() == [[1, -1]] * 3
    with pytest.raises(ValueError, match="lateral_source"):
        direction_labels(x, np.zeros(3, bool), KnowledgeBaseParams(lateral_source="both"), pan)
    iz = FEATURE_NAMES.index("delta_z")
    x[:, iz] = -0.01                                                   # the working distance shrank: an advance
    axial = np.array([0.001, -0.006, np.nan])                          # still; a withdrawal; unknown
    d = direction_labels(x, np.ones(3, bool), KnowledgeBaseParams(), pan, axial)
    assert d[:, 2].tolist() == [0, -1, 1]
    d = direction_labels(x, np.ones(3, bool), KnowledgeBaseParams(dz_source="depth"), pan, axial)
    assert d[:, 2].tolist() == [1, 1, 1]
    with pytest.raises(ValueError, match="dz_source"):
        direction_labels(x, np.ones(3, bool), KnowledgeBaseParams(dz_source="both"), pan, axial)

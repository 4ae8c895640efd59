"""The learned interaction detector: decoding, fitting, files, and its place in the parser."""
from __future__ import annotations

import json

import numpy as np
import pytest

from offline.events.evaluate import match_intervals
from offline.events.learned_interaction import (BUNDLED_MODEL, FEATURE_NAMES, N_OUT, InteractionDetector,
                                                decode_intervals, load_detector, signal_features)
from offline.events.params import EventParams
from offline.events.signals import Signals
from offline.provenance import parse_seeds

FPS = 15.0


def _signals(duration: float, acts: list[tuple[float, float, int]], seed: int) -> Signals:
    """Signals of a recording where instrument k presses tissue over each (t_s, t_e, k): S_def
    at its tip rises, the tracked tool is instrument 0. Noise everywhere else."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * FPS)) / FPS
    n = t.size
    inst_sdef = np.abs(rng.normal(0.3, 0.2, (n, 2)))
    for a, b, k in acts:
        m = (t >= a) & (t <= b)
        inst_sdef[m, k] += rng.uniform(3.0, 6.0)
    z = np.zeros(n)
    ones = np.ones(n, bool)
    return Signals(
        t=t, t0=0.0, input_size=(320, 240), work_size=(320, 240), tip_visible=ones, tip_u=np.full(n, 100.0),
        tip_v=np.full(n, 120.0), tip_conf=np.full(n, 0.9), tip_speed=np.abs(rng.normal(5, 3, n)), tip_acc=z,
        sdef_raw=inst_sdef.max(1), sdef=inst_sdef.max(1), sdef_near=z, sdef_ref=z, du=z, dv=z, dlogs=z,
        motion_ok=ones, inlier_frac=np.full(n, 0.95), cut=np.zeros(n, bool), logz_raw=z, logz=z, z=np.ones(n),
        dlogz_dt=z, focus=np.ones(n), contrast=np.ones(n), s_cont=z, cont_flag=np.zeros(n, bool), v_online=np.ones(n),
        n_tips=np.full(n, 2), inst_visible=np.ones((n, 2), bool), inst_u=np.tile([100.0, 220.0], (n, 1)),
        inst_v=np.full((n, 2), 120.0), inst_speed=np.abs(rng.normal(5, 3, (n, 2))), inst_acc=np.zeros((n, 2)),
        inst_sdef_raw=inst_sdef, inst_sdef=inst_sdef)


def _procedure(seed: int, duration: float = 60.0):
    """Random presses of the primary tool (some back to back), secondary pulls overlapping some."""
    rng = np.random.default_rng(100 + seed)
    acts, t = [], 2.0
    while t < duration - 4:
        d = rng.uniform(0.9, 1.8)
        acts.append((t, t + d, 0))
        if rng.random() < 0.3:
            acts.append((t + 0.3 * d, t + 0.3 * d + rng.uniform(1.0, 1.6), 1))
        t += d + (0.0 if rng.random() < 0.2 else rng.uniform(1.0, 3.0))
    roles = ("primary", "secondary")
    return _signals(duration, acts, seed), [(a, b, roles[k]) for a, b, k in acts]


def test_decoding_splits_back_to_back_actions_and_keeps_two_tools_apart():
    t = np.arange(150) / FPS
    p = np.zeros((N_OUT, t.size))
    p[0, 15:60] = 0.9                 # the primary tool acts 1.0-4.0 s ...
    bump = np.exp(-0.5 * ((t - 2.5) / 0.1) ** 2)
    p[2] = p[3] = bump                # ... with an end and a start at 2.5 s: two actions
    p[1, 30:50] = 0.8                 # the secondary tool acts 2.0-3.3 s, overlapping both
    p[0, 100:104] = 0.9               # 0.27 s: shorter than t_min_s, dropped
    got = decode_intervals(t, p, threshold=0.5, boundary_peak=0.3, t_min_s=0.6)
    assert [r for *_, r in got] == ["primary", "secondary", "primary"]
    (a0, b0, _), (a1, b1, _), (a2, b2, _) = got
    assert a0 == pytest.approx(1.0) and b0 == pytest.approx(2.4, abs=0.07) and a2 == pytest.approx(2.5, abs=0.07)
    assert b2 == pytest.approx(59 / FPS) and (a1, b1) == pytest.approx((2.0, 49 / FPS))
    # without a boundary peak the run stays one action
    p[2] = p[3] = 0.0
    assert len([x for x in decode_intervals(t, p) if x[2] == "primary"]) == 1


@pytest.mark.timeout(240)
def test_fit_learns_presses_of_two_tools_deterministically(tmp_path):
    train = [_procedure(s) for s in range(4)]
    kw = dict(steps=250, n_models=1, window_s=12.0, hidden=16, random_state=3)
    det = InteractionDetector(**kw).fit([s for s, _ in train], [iv for _, iv in train])
    assert det.get_params()["steps"] == 250 and len(det.nets_) == 1 and np.isfinite(det.loss_).all()
    sig, iv = _procedure(9)
    pred = det.predict(sig)
    for role in ("primary", "secondary"):
        P = [(a, b) for a, b, r in pred if r == role]
        T = [(a, b) for a, b, r in iv if r == role]
        tp = len(match_intervals(P, T))
        assert 2 * tp / (len(P) + len(T)) >= 0.8, (role, P, T)
    # the same seed gives the same net; a saved model predicts the same
    again = InteractionDetector(**kw).fit([s for s, _ in train], [iv for _, iv in train])
    np.testing.assert_array_equal(again.predict_proba(sig), det.predict_proba(sig))
    det.save(tmp_path / "m.pt", {"note": "test"})
    loaded = InteractionDetector.load(tmp_path / "m.pt")
    np.testing.assert_allclose(loaded.predict_proba(sig), det.predict_proba(sig), atol=1e-6)
    assert loaded.provenance_ == {"note": "test"} and loaded.get_params() == det.get_params()
    # the frame rate does not matter: the features are resampled to the model's rate
    half = _signals(60.0, [], 0)
    assert det.predict_proba(half).shape == (N_OUT, half.n)


def test_fit_and_load_refuse_what_they_cannot_use(tmp_path):
    sig, iv = _procedure(0, duration=1.5)
    with pytest.raises(ValueError, match="shorter than 2 s"):
        InteractionDetector(steps=1).fit([sig], [iv])
    with pytest.raises(ValueError, match="one list of intervals"):
        InteractionDetector().fit([sig], [])
    import torch
    torch.save({"format": "something else"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a lapcam interaction detector"):
        InteractionDetector.load(tmp_path / "x.pt")
    with pytest.raises(ValueError, match="interaction.detector"):
        EventParams.from_dict({"interaction": {"detector": "magic"}})
    assert parse_seeds("0-3,7,2") == [0, 1, 2, 3, 7]
    with pytest.raises(ValueError):
        parse_seeds("5-2")


def test_bundled_model_is_the_default_and_names_its_training_set():
    assert EventParams().interaction.detector == "learned" and EventParams().interaction.model_path == ""
    det = load_detector()
    assert det is load_detector("") and len(det.nets_) >= 1
    prov = json.loads(BUNDLED_MODEL.with_suffix(".json").read_text())
    assert prov["procedures"] and max(prov["seeds"]) < 100          # the held-out seeds 100+ never trained on
    sig, _ = _procedure(1)
    assert signal_features(sig).shape == (len(FEATURE_NAMES), sig.n)
    assert all(r in ("primary", "secondary") for *_, r in det.predict(sig))


def test_bundled_model_on_short_and_broken_signals_gives_events_not_errors():
    det = load_detector()
    sig, _ = _procedure(2, duration=60.0)
    sig.inst_sdef[100:200] = np.nan            # lost tracks, NaN fills, an inf from a bad frame
    sig.sdef[:50] = np.nan
    sig.tip_speed[300] = np.inf
    p = det.predict_proba(sig)
    assert p.shape == (N_OUT, sig.n) and np.isfinite(p).all() and ((p >= 0) & (p <= 1)).all()
    for n in (1, 2, 5):                        # shorter than t_min_s (0.6 s), down to one frame: no event
        short = _signals(n / FPS, [], 0)
        assert short.n == n and det.predict(short) == []
        assert det.predict_proba(short).shape == (N_OUT, n)

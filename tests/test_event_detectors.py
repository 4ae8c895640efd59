"""Detectors on synthetic signals through the parser: the learned depth detector (features, fitting,
files) and the visibility rule around a cleaning withdrawal."""
from __future__ import annotations

import numpy as np
import pytest

from offline.events.evaluate import match_intervals
from offline.events.learned_depth import DEPTH_FEATURES, DepthDetector, depth_features
from offline.events.params import EventParams
from offline.events.parse import detect_events
from offline.events.signals import Signals
from offline.events.train_detector import DETECTORS, _role

FPS = 15.0


def _signals(duration: float, moves: list[tuple[float, float, float]], seed: int) -> Signals:
    """A recording without joint states (the depth source is the image cue) whose log working
    distance ramps by dlz over each (t_s, t_e, dlz), with measurement noise and slow drift."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * FPS)) / FPS
    n = t.size
    lz = np.zeros(n)
    for a, b, d in moves:
        lz += d * np.clip((t - a) / (b - a), 0.0, 1.0)
    lz += 0.01 * np.sin(0.3 * t + seed) + rng.normal(0.0, 0.001, n)
    dlz = np.gradient(lz, t)
    z = np.zeros(n)
    ones = np.ones(n, bool)
    return Signals(
        t=t, t0=0.0, input_size=(320, 240), work_size=(320, 240), tip_visible=ones, tip_u=np.full(n, 160.0),
        tip_v=np.full(n, 120.0), tip_conf=np.full(n, 0.9), tip_speed=z, tip_acc=z, sdef_raw=z, sdef=z, sdef_near=z,
        sdef_ref=z, du=rng.normal(0, 0.3, n), dv=rng.normal(0, 0.3, n), dlogs=-dlz / FPS, motion_ok=ones,
        inlier_frac=np.full(n, 0.95), cut=np.zeros(n, bool), logz_raw=lz, logz=lz, z=np.exp(lz), dlogz_dt=dlz,
        focus=np.ones(n), contrast=np.ones(n), s_cont=z, cont_flag=np.zeros(n, bool), v_online=np.ones(n),
        brightness=np.full(n, 120.0))


def _procedure(seed: int, duration: float = 60.0):
    """Advances and retreats of 0.8-2.5 s and 10-30 % of the distance, with pauses between."""
    rng = np.random.default_rng(200 + seed)
    moves, t = [], 2.0
    while t < duration - 5:
        d = rng.uniform(0.8, 2.5)
        moves.append((t, t + d, float(rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.3))))
        t += d + rng.uniform(1.5, 4.0)
    return _signals(duration, moves, seed), [(a, b, "advance" if dz < 0 else "retreat") for a, b, dz in moves]


def test_features_are_finite_and_carry_the_rules_events():
    sig, iv = _procedure(0)
    sig.du[10:20] = np.nan
    X = depth_features(sig)
    assert X.shape == (len(DEPTH_FEATURES), sig.n) and np.isfinite(X).all()
    assert X[DEPTH_FEATURES.index("metric")].max() == 0.0           # no joint states: the image cue
    rules = X[DEPTH_FEATURES.index("rules_advance")] + X[DEPTH_FEATURES.index("rules_retreat")]
    inside = np.zeros(sig.n, bool)
    for a, b, _ in iv:
        inside |= (sig.t >= a) & (sig.t <= b)
    assert rules[inside].mean() > 0.5 and rules[~inside].mean() < 0.2
    assert _role("depth", {"type": "depth", "subtype": "retreat"}) == "retreat"
    assert _role("depth", {"type": "interaction"}) is None and DETECTORS["depth"] is DepthDetector


@pytest.mark.timeout(240)
def test_fit_learns_advances_and_retreats_and_the_parser_uses_a_saved_model(tmp_path):
    train = [_procedure(s) for s in range(4)]
    kw = dict(steps=250, n_models=1, window_s=12.0, hidden=16, random_state=1)
    det = DepthDetector(**kw).fit([s for s, _ in train], [iv for _, iv in train])
    assert np.isfinite(det.loss_).all()
    sig, iv = _procedure(9)
    pred = det.predict(sig)
    for role in ("advance", "retreat"):
        P = [(a, b) for a, b, r in pred if r == role]
        T = [(a, b) for a, b, r in iv if r == role]
        assert 2 * len(match_intervals(P, T)) / (len(P) + len(T)) >= 0.8, (role, P, T)
    det.save(tmp_path / "d.pt", {"note": "test"})
    loaded = DepthDetector.load(tmp_path / "d.pt")
    np.testing.assert_allclose(loaded.predict_proba(sig), det.predict_proba(sig), atol=1e-6)
    # the parser with depth.detector "learned" gives the model's intervals as its depth events
    p = EventParams.from_dict({"depth": {"detector": "learned", "model_path": str(tmp_path / "d.pt")}})
    got = [(e.t_s, e.t_e, e.subtype) for e in detect_events(sig, p) if e.type == "depth"]
    assert len(got) == len(pred) >= 4 and [r for *_, r in got] == [r for *_, r in pred]
    np.testing.assert_allclose([x[:2] for x in got], [x[:2] for x in pred])
    with pytest.raises(ValueError, match="not a lapcam depth detector"):
        DepthDetector.load(_interaction_model())
    with pytest.raises(ValueError, match="depth.detector"):
        EventParams.from_dict({"depth": {"detector": "magic"}})


def _interaction_model():
    from offline.events.learned_interaction import BUNDLED_MODEL
    return BUNDLED_MODEL


def test_the_view_settling_after_a_cleaning_withdrawal_is_not_smoke():
    """A withdrawal (dark scope, 10-14 s), then 2.5 s of a dull view as the scope comes back:
    smoke by the visibility rule unless it falls in the settling time after the cleaning."""
    sig, _ = _procedure(3, duration=40.0)
    t = sig.t
    sig.brightness = np.where((t >= 10) & (t <= 14), 15.0, 120.0)
    dull = (t > 15.2) & (t < 17.7)
    sig.focus = np.where(dull, 0.3, 1.0)
    sig.contrast = np.where(dull, 0.3, 1.0)
    sig.saturation = np.where(dull, 0.3, 0.6)

    def vis(settle: float) -> list[tuple[float, float]]:
        p = EventParams.from_dict({"visibility": {"after_cleaning_s": settle}})
        return [(e.t_s, e.t_e) for e in detect_events(sig, p) if e.type == "visibility"]

    assert len(vis(0.0)) == 1 and 15.0 <= vis(0.0)[0][0] <= 16.0, vis(0.0)
    assert vis(4.0) == []

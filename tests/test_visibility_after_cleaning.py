"""The visibility rule around a cleaning withdrawal, through the parser, on synthetic signals."""
from __future__ import annotations

import numpy as np

from offline.events.params import EventParams
from offline.events.parse import detect_events
from offline.events.signals import Signals

FPS = 15.0


def _signals(duration: float, seed: int = 0) -> Signals:
    """A clear, still view with a noisy background motion; nothing happens."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * FPS)) / FPS
    n = t.size
    z = np.zeros(n)
    ones = np.ones(n, bool)
    return Signals(
        t=t, t0=0.0, input_size=(320, 240), work_size=(320, 240), tip_visible=ones, tip_u=np.full(n, 160.0),
        tip_v=np.full(n, 120.0), tip_conf=np.full(n, 0.9), tip_speed=z, tip_acc=z, sdef_raw=z, sdef=z, sdef_near=z,
        sdef_ref=z, du=rng.normal(0, 0.3, n), dv=rng.normal(0, 0.3, n), dlogs=z, motion_ok=ones,
        inlier_frac=np.full(n, 0.95), cut=np.zeros(n, bool), logz_raw=z, logz=z, z=np.ones(n), dlogz_dt=z,
        focus=np.ones(n), contrast=np.ones(n), s_cont=z, cont_flag=np.zeros(n, bool), v_online=np.ones(n),
        brightness=np.full(n, 120.0))


def test_the_view_settling_after_a_cleaning_withdrawal_is_not_smoke():
    """A withdrawal (dark scope, 10-14 s), then 2.5 s of a dull view as the scope comes back:
    smoke by the visibility rule unless it falls in the settling time after the cleaning."""
    sig = _signals(40.0)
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

"""The visibility rules around a cleaning withdrawal and on a close-up, through the parser, on synthetic signals."""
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


def test_a_close_up_the_parallax_fit_sees_is_not_smoke_but_smoke_that_blinds_the_fit_is():
    """A dull view for 3 s (20-23 s).  Where the parallax fit holds through it and puts the tissue
    at a third of its usual distance, it is the scope's light over-lighting a close-up; where the
    fit holds on (almost) every frame, the view is clear enough for it; where the fit fails
    through it, or on every other frame (smoke veils the texture), it is smoke."""
    sig = _signals(60.0)
    t = sig.t
    dull = (t > 20.0) & (t < 23.0)
    sig.focus = np.where(dull, 0.4, 1.0)
    sig.contrast = np.where(dull, 0.4, 1.0)
    sig.saturation = np.where(dull, 0.4, 0.6)

    def vis(rho: np.ndarray, close_rel: float = 0.6, fit_share: float = 0.9) -> list[tuple[float, float]]:
        sig.par_rho = rho
        p = EventParams.from_dict({"visibility": {"close_rel": close_rel, "fit_share": fit_share}})
        return [(e.t_s, e.t_e) for e in detect_events(sig, p) if e.type == "visibility"]

    usual = 1.0 / 0.07                                 # 70 mm
    close_up = np.where(dull, 3.0 * usual, usual)
    blinded = np.where(dull, np.nan, usual)
    assert vis(close_up) == []
    assert vis(close_up, fit_share=0.0) == []          # the close-up rule alone
    assert len(vis(close_up, close_rel=0.0, fit_share=0.0)) == 1      # both rules off: taken for smoke
    found = vis(blinded)
    assert len(found) == 1 and 19.5 <= found[0][0] <= 21.0, found
    # near, but not much nearer than usual, the fit holding on every frame: not a close-up ...
    near = np.where(dull, 1.3 * usual, usual)
    assert len(vis(near, fit_share=0.0)) == 1
    assert vis(near) == []                             # ... but a view the fit sees through: not smoke
    # the fit failing on half of the dull frames (a veil that blinds it now and then): smoke
    half = np.where(dull & (np.arange(t.size) % 2 == 0), np.nan, usual)
    assert len(vis(half)) == 1


def test_the_instruments_grey_metal_does_not_count_as_a_veil():
    """Saturation and dark channel are the tissue's: two grey instruments over a third of the
    view leave them where the tissue has them (smoke lowers the one and raises the other)."""
    from offline.events.signals import tissue_colour

    rng = np.random.default_rng(0)
    cells = np.empty((48, 64, 3), np.float32)
    cells[...] = (170.0, 70.0, 60.0)                      # reddish tissue
    cells += rng.normal(0.0, 3.0, cells.shape).astype(np.float32)
    clear = tissue_colour(cells, 20.0)
    tool = np.zeros((48, 64), bool)
    tool[:, :10] = tool[:, -11:] = True                    # two shafts from the sides
    with_tools = cells.copy()
    with_tools[tool] = 150.0                               # grey metal: no chroma, a high minimum
    sat_all, dark_all = tissue_colour(with_tools, 20.0)
    sat, dark = tissue_colour(with_tools, 20.0, tool.ravel())
    assert sat_all < 0.85 * clear[0] and dark_all > 1.3 * clear[1]   # counted, the metal reads as haze
    assert abs(sat - clear[0]) < 0.01 and abs(dark - clear[1]) < 2.0
    # a view all instrument: the lit cells, not nothing
    assert tissue_colour(with_tools, 20.0, np.ones(48 * 64, bool)) == (sat_all, dark_all)

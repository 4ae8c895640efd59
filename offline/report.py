"""Turn one or two run bags into the paper's closed-loop metrics and a one-page figure.

    python -m offline.report BAG [BAG_B] [--out DIR] [--label A --label B]

One bag: a metrics table plus report.png (scope-tip 3D trajectory, centering error,
image shaking, trajectory spectrum with the 4 Hz line, working distance against
its setpoint). Two bags (e.g. the baseline and the system on the same scenario):
the same side by side, with B/A ratios. A metric whose inputs are missing from
a bag is reported as unavailable, never as a number.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from offline import metrics as M
from lapcam_nodes.bag import BagError
from offline.run_data import RunData, load_run

MODE_TRACKING = 1


@dataclass
class Metric:
    name: str
    value: float
    unit: str = ""
    note: str = ""          # why unavailable, or how it was computed


@dataclass
class RunMetrics:
    label: str
    metrics: list[Metric] = field(default_factory=list)
    series: dict = field(default_factory=dict)   # for the figure

    def add(self, name, value, unit="", note=""):
        self.metrics.append(Metric(name, float(value) if value is not None else math.nan, unit, note))

    def value(self, name) -> float:
        return next((m.value for m in self.metrics if m.name == name), math.nan)


def _na(rm: RunMetrics, name: str, unit: str, why: str):
    rm.add(name, math.nan, unit, f"unavailable: {why}")


def compute(run: RunData, label: str, target_px: float = 30.0, hold_s: float = 0.5,
            with_shaking: bool = True) -> RunMetrics:
    rm = RunMetrics(label)
    tr, st = run.truth, run.status
    if len(tr):
        t = tr.t - tr.t[0]
        inview = tr["in_view"].astype(bool)
        rm.add("tip in view", 100.0 * M.fraction_in_view(inview), "%")
        two = tr["second_present"].astype(bool)
        if two.any():
            rm.add("both tips in view", 100.0 * M.fraction_in_view((inview & tr["second_in_view"].astype(bool))[two]),
                   "%", "samples with the second instrument in the scene")
        err = np.hypot(tr["tip_u"] - _centre(run)[0], tr["tip_v"] - _centre(run)[1])
        err = np.where(inview, err, np.nan)
        rm.series["t_truth"], rm.series["e_cen_t"] = t, err
        rm.add("e_cen (true tip vs f_d)", M.centering_error(
            np.c_[tr["tip_u"], tr["tip_v"]][inview], np.tile(_centre(run), (int(inview.sum()), 1))), "px",
            "ground-truth tip pixel vs the image centre (baseline f_d), frames with the tip in view")
        ttt = M.time_to_target(t, np.where(inview, err, np.inf), target_px, hold_s)
        rm.add("time to target", ttt, "s", f"error < {target_px:.0f} px held {hold_s} s")
        rcm = M.rcm_error_stats(tr["rcm_error_mm"])
        rm.add("RCM error mean", rcm["mean"], "mm")
        rm.add("RCM error max", rcm["max"], "mm")
        xyz = np.c_[tr["cam_x"], tr["cam_y"], tr["cam_z"]]
        rm.series["xyz"] = xyz
        hf = M.high_frequency_ratio(t, xyz)
        for k, axis in enumerate("xyz"):
            rm.add(f"R_{axis} (paper, incl. mean)", hf["paper"][k], "")
        for k, axis in enumerate("xyz"):
            rm.add(f"R_{axis} (mean removed)", hf["mean_removed"][k], "")
        rm.series["spectrum"] = hf.get("spectrum")
        rm.add("pose jitter J (RMS)", M.pose_jitter(t, xyz), "m/s",
               "RMS of scope-tip velocity above a 2 Hz zero-phase Butterworth low-pass")
    else:
        for name, unit in (("tip in view", "%"), ("e_cen (true tip vs f_d)", "px"), ("time to target", "s"),
                           ("RCM error mean", "mm"), ("RCM error max", "mm"), ("pose jitter J (RMS)", "m/s")):
            _na(rm, name, unit, "no /sim/truth in the bag")
    if len(st):
        ts = st.t - st.t[0]
        lam, lam_d = st["lam"], st["lam_d"]
        ok = np.isfinite(lam) & np.isfinite(lam_d)
        de = M.depth_error(lam[ok], lam_d[ok])
        rm.add("e_depth (lambda)", de["abs"], "")
        rm.add("relative depth error", 100.0 * de["rel"], "%")
        rm.add("e_depth (mm along the shaft)", 1000.0 * 0.38 * de["abs"], "mm", "scope length 0.38 m")
        rm.series["t_status"], rm.series["lam"], rm.series["lam_d"] = ts, lam, lam_d
        rm.add("tracking cycles", 100.0 * float(np.mean(st["mode"] == MODE_TRACKING)), "%")
        rm.add("filter max violation", float(np.nanmax(st["qp_violation"])), "",
               "the QP filter's own check of every command")
        rm.add("QP failures", float(np.sum(~st["qp_ok"].astype(bool))), "cycles")
        rm.add("controller compute p99", float(np.percentile(st["compute_ms"], 99)), "ms")
    else:
        _na(rm, "e_depth (lambda)", "", "no controller status in the bag")
    if len(run.cleaning):
        st_c = run.cleaning["state"]
        starts = int(np.sum((st_c[1:] != 0) & (st_c[:-1] == 0)) + (st_c[0] != 0))
        rm.add("cleaning sequences", starts, "", "withdrawals started by the lens-cleaning supervisor")
    else:
        _na(rm, "cleaning sequences", "", "no /lapcam/cleaning/state in the bag")
    if with_shaking and run.image_topic is not None:
        S, s_t = M.image_shaking(run.frames_gray())
        rm.add("image shaking S", S, "px", "KLT median feature displacement per frame")
        rm.series["s_t"] = np.asarray(s_t)
    else:
        _na(rm, "image shaking S", "px", "no images in the bag" if run.image_topic is None else "skipped")
    return rm


def _centre(run: RunData) -> np.ndarray:
    st = run.status
    if len(st) and np.isfinite(st["fd_u"]).any():
        # the reactive baseline's f_d is the image centre: take it from the status
        fd = np.c_[st["fd_u"], st["fd_v"]]
        ok = np.isfinite(fd).all(axis=1)
        return np.median(fd[ok], axis=0)
    return np.array([320.0, 240.0])


def format_table(runs: list[RunMetrics]) -> str:
    names = [m.name for m in runs[0].metrics]
    head = f"{'metric':34s}" + "".join(f"{r.label:>16s}" for r in runs)
    if len(runs) == 2:
        head += f"{'B/A':>9s}"
    lines = [head, "-" * len(head)]
    for n in names:
        ms = [next((m for m in r.metrics if m.name == n), None) for r in runs]
        unit = ms[0].unit if ms[0] else ""
        row = f"{(n + (f' [{unit}]' if unit else '')):34s}"
        for m in ms:
            row += f"{'n/a':>16s}" if m is None or not math.isfinite(m.value) else f"{m.value:16.4g}"
        if len(runs) == 2:
            a, b = (m.value if m else math.nan for m in ms)
            row += f"{b / a:9.3f}" if math.isfinite(a) and math.isfinite(b) and a != 0 else f"{'':9s}"
        lines.append(row)
    notes = [f"  {m.name}: {m.note}" for r in runs[:1] for m in r.metrics if m.note]
    return "\n".join(lines + (["notes:"] + notes if notes else []))


def plot(runs: list[RunMetrics], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 7.5), dpi=80)
    ax3 = fig.add_subplot(2, 3, 1, projection="3d")
    axes = [fig.add_subplot(2, 3, k) for k in (2, 3, 4, 5)]
    for r in runs:
        s = r.series
        if "xyz" in s:
            xyz = 1000.0 * (s["xyz"] - s["xyz"][0])
            ax3.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], lw=1, label=r.label)
        if "e_cen_t" in s:
            axes[0].plot(s["t_truth"], s["e_cen_t"], lw=0.8, label=r.label)
        if "s_t" in s:
            axes[1].plot(np.arange(len(s["s_t"])) / 30.0, s["s_t"], lw=0.8, label=r.label)
        if s.get("spectrum") is not None:
            f, p = s["spectrum"]
            axes[2].semilogy(f[1:], p[1:] + 1e-18, lw=0.8, label=r.label)
        if "lam" in s:
            axes[3].plot(s["t_status"], 380.0 * s["lam"], lw=1, label=f"{r.label} lambda*L")
            axes[3].plot(s["t_status"], 380.0 * s["lam_d"], "--", lw=1, label=f"{r.label} setpoint")
    ax3.set_title("scope-tip trajectory (mm, from start)")
    axes[0].set(title="centering error (true tip)", xlabel="s", ylabel="px")
    axes[1].set(title="image shaking s(t) (KLT)", xlabel="s (at 30 fps)", ylabel="px/frame")
    axes[2].axvline(4.0, color="r", lw=1)
    axes[2].set(title="scope-tip spectrum (mean removed), 4 Hz line", xlabel="Hz", ylabel="power")
    axes[3].set(title="external shaft length vs setpoint", xlabel="s", ylabel="mm")
    for a in axes + [ax3]:
        a.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bags", nargs="+", help="one bag, or two to compare (A then B)")
    ap.add_argument("--label", action="append", help="a name per bag")
    ap.add_argument("--out", default=None, help="folder for report.png, metrics.json, metrics.txt")
    ap.add_argument("--no-shaking", action="store_true", help="skip the KLT pass over the images")
    a = ap.parse_args(argv)
    if len(a.bags) > 2:
        ap.error("give one or two bags")
    labels = a.label or [Path(b).name for b in a.bags]
    try:
        runs = [compute(load_run(b), lab, with_shaking=not a.no_shaking) for b, lab in zip(a.bags, labels)]
    except BagError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    table = format_table(runs)
    print(table)
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.txt").write_text(table + "\n")
        (out / "metrics.json").write_text(json.dumps(
            {r.label: {m.name: (m.value if math.isfinite(m.value) else None) for m in r.metrics}
             for r in runs}, indent=1))
        print(f"figure: {plot(runs, out / 'report.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

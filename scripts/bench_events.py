#!/usr/bin/env python3
"""Event parser throughput: seconds of video per wall second per core, and CPU seconds.

    python scripts/bench_events.py [--src /tmp/lapcam_procedures/tune] [--bags 2] [--seconds 20]
        [--before REV [--before-without COMMIT ...]] [--after REV] [--sizes 320,640]
        [--modes w1,w2,address] [--work /tmp/lapcam_bench_events] [--out benchmarks/events_speed.txt]
        [--f1 BEFORE.json AFTER.json] [--note TEXT ...]

    e.g. before = HEAD without the speed-up commit, after = HEAD (both git worktrees, so
    uncommitted edits of others in this checkout change neither):
    python scripts/bench_events.py --before HEAD --before-without 6af303e --after HEAD --seconds 10

What it does, all on this machine (127.0.0.1 only):

1. bench bags: the first ``--seconds`` of ``--bags`` procedure bags under ``--src``, copied
   message by message (320x240 at 15 fps, as recorded), and the same upscaled to 640x480
   at 30 fps (each frame resized with INTER_LINEAR, a frame blended from its two
   neighbours inserted between them, the camera K scaled with the image), written with
   lapcam_nodes.bag.BagWriter under ``--work``;
2. for the code before (``git worktree`` of ``--before`` under ``--work``, the
   ``--before-without`` commits reversed in it, run with PYTHONPATH pointing at it) and
   after (``--after``'s worktree, or this checkout), and for each size:
   ``python -m offline.events parse-dir DIR --workers 1``, ``--workers 2``, and
   ``--address tcp://127.0.0.1:PORT`` against a ``dask scheduler`` and a ``dask worker
   --nworkers 2 --nthreads 1`` that this script starts (127.0.0.1, no dashboard) and stops
   by their pids;
3. writes ``--out``: per run the video seconds, the map's wall time, video s per wall s
   per core, the CPU seconds of the whole process tree (parse-dir, its Dask workers, or
   the separately started scheduler and workers: Dask start-up and imports included),
   video s per CPU s, the parse-only CPU seconds the workers report (code that has
   parse_one's ``cpu_s``) and the
   1-minute load average before and after the run (the cores are shared: wall figures
   are pessimistic when the load is above the core count).

The events of the before and after runs are compared bag by bag (same events: types,
times, features); a difference is printed and written to the report.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dask_cli() -> str:
    """The ``dask`` command of this interpreter's environment (also when it is not on PATH)."""
    exe = Path(sys.executable).parent / "dask"
    return str(exe) if exe.is_file() else (shutil.which("dask") or "dask")


def _load() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# ---------------------------------------------------------------------------- bench bags
def make_bags(src: Path, out: Path, n_bags: int, seconds: float, hd: bool) -> list[Path]:
    """The first ``seconds`` of ``n_bags`` bags under ``src`` into ``out`` (320x240 copy,
    or 640x480 at twice the frame rate when ``hd``)."""
    import cv2

    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.cdr import cdr_camera_info, cdr_image_rgb8
    from lapcam_nodes.image_codec import image_to_rgb
    from offline.events.parse import find_bags

    bags = find_bags(src)[:n_bags]
    if not bags:
        raise SystemExit(f"no bags under {src}")
    out.mkdir(parents=True, exist_ok=True)
    for old in out.iterdir():          # bags of an earlier run with another --src / --bags: not these
        if old.is_dir() and old.name not in {b.name for b in bags}:
            shutil.rmtree(old)
    made = []
    for b in bags:
        dst = out / b.name
        made.append(dst)
        if (dst / "metadata.yaml").is_file():
            continue
        if dst.exists():
            shutil.rmtree(dst)
        r = BagReader(b)
        topics = {t: ty for t, ty in r.topics().items()
                  if ty in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/JointState")}
        t_first, _ = r.time_range()
        end_ns = t_first + int(seconds * 1e9)
        prev = None   # (stamp ns, log ns, frame_id, rgb) of the last image (hd)
        with BagWriter(dst, compression="none") as w:
            for t, ty in topics.items():
                w.add_topic(t, ty)
            if not hd:
                for topic, _ty, t_ns, data in r.messages(list(topics), end_ns=end_ns):
                    w.write(topic, data, t_ns)
                continue
            for topic, ty, t_ns, msg in r.decoded(list(topics), end_ns=end_ns):
                if ty == "sensor_msgs/msg/Image":
                    st = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                    rgb = cv2.resize(image_to_rgb(msg), (640, 480), interpolation=cv2.INTER_LINEAR)
                    if prev is not None:
                        mid = cv2.addWeighted(prev[3], 0.5, rgb, 0.5, 0.0)
                        w.write(topic, cdr_image_rgb8((prev[0] + st) // 2, msg.header.frame_id, mid),
                                (prev[1] + t_ns) // 2)
                    w.write(topic, cdr_image_rgb8(st, msg.header.frame_id, rgb), t_ns)
                    prev = (st, t_ns, msg.header.frame_id, rgb)
                elif ty == "sensor_msgs/msg/CameraInfo":
                    st = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                    K = np.asarray(msg.k, float).reshape(3, 3).copy()
                    K[0, :] *= 640.0 / msg.width
                    K[1, :] *= 480.0 / msg.height
                    w.write(topic, cdr_camera_info(st, msg.header.frame_id, K, 640, 480), t_ns)
                else:
                    w.write(topic, r_raw_cdr(msg), t_ns)
    return made


def r_raw_cdr(msg) -> bytes:
    from lapcam_nodes.bag.cdr import cdr_joint_state

    st = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return cdr_joint_state(st, list(msg.name), list(msg.position), list(msg.velocity))


# ---------------------------------------------------------------------------- runs
def _env(code: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(code) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def run_parse_dir(code: Path, bag_dir: Path, out_dir: Path, mode: str, log) -> dict:
    """One parse-dir run; mode 'w1', 'w2' or 'address'. Returns its figures."""
    if out_dir.exists():
        shutil.rmtree(out_dir)
    js = out_dir.with_suffix(".json")
    cmd = [sys.executable, "-m", "offline.events", "parse-dir", str(bag_dir), "--out-dir", str(out_dir),
           "--no-progress", "--json", str(js)]
    env = _env(code)
    procs: list[subprocess.Popen] = []
    load0 = _load()
    cpu0 = _children_cpu()
    try:
        if mode == "address":
            port = _free_port()
            addr = f"tcp://127.0.0.1:{port}"
            procs.append(subprocess.Popen(
                [_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                cwd=code, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            procs.append(subprocess.Popen(
                [_dask_cli(), "worker", addr, "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1",
                 "--no-dashboard"],
                cwd=code, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            _wait_workers(addr, 2, env, code)
            cmd += ["--address", addr]
            shown = "--address " + addr + "  (dask scheduler + dask worker --nworkers 2 --nthreads 1)"
        else:
            cmd += ["--workers", mode[1:]]
            shown = "--workers " + mode[1:]
        log(f"  {code.name}: parse-dir {bag_dir.name} {shown}")
        p = subprocess.run(cmd, cwd=code, env=env, capture_output=True, text=True)
        if p.returncode not in (0, 1):
            raise RuntimeError(f"parse-dir failed ({p.returncode}): {p.stderr[-2000:]}")
    finally:
        for pr in reversed(procs):          # worker first, then the scheduler: by their pids
            if pr.poll() is None:
                os.kill(pr.pid, signal.SIGTERM)
                try:
                    pr.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.kill(pr.pid, signal.SIGKILL)
                    pr.wait()
    cpu = _children_cpu() - cpu0
    s = json.loads(js.read_text())
    workers = int(s.get("workers") or 1)
    video = float(s["video_s"])
    wall = float(s["map_wall_s"])
    worker_cpu = float(s["cpu_s"]) if "cpu_s" in s else float("nan")
    return {"mode": mode, "workers": workers, "bags": s["bags"], "ok": s["ok"], "video_s": video,
            "wall_s": wall, "per_core": video / wall / workers, "cpu_tree_s": cpu,
            "video_per_cpu": video / cpu if cpu > 0 else float("nan"), "parse_cpu_s": worker_cpu,
            "video_per_parse_cpu": video / worker_cpu if worker_cpu > 0 else float("nan"),
            "load0": load0, "load1": _load(), "out_dir": str(out_dir)}


def _wait_workers(addr: str, n: int, env: dict, code: Path, timeout: float = 120.0) -> None:
    probe = ("import sys; from distributed import Client; c = Client(sys.argv[1], timeout='30s'); "
             "c.wait_for_workers(int(sys.argv[2]), timeout=float(sys.argv[3])); c.close()")
    subprocess.run([sys.executable, "-c", probe, addr, str(n), str(timeout)], cwd=code, env=env,
                   check=True, capture_output=True)


def _events_of(out_dir: Path) -> dict[str, list]:
    d = {}
    for f in sorted(out_dir.glob("*.events.json")):
        d[f.name] = json.loads(f.read_text())["events"]
    return d


def _compare(eb: dict[str, list], ea: dict[str, list]) -> str:
    """'identical'; or the same events (type, subtype, t_s, t_e per bag) whose x_k differ by
    at most some amount; or 'DIFFERENT'."""
    if eb == ea:
        return "identical"
    key = lambda e: (e.get("type"), e.get("subtype"), e.get("t_s"), e.get("t_e"))  # noqa: E731
    if eb.keys() != ea.keys() or any([key(e) for e in eb[k]] != [key(e) for e in ea[k]] for k in eb):
        return "DIFFERENT"
    dx = 0.0
    for k in eb:
        for x, y in zip(eb[k], ea[k]):
            for u, v in zip(x.get("x") or [], y.get("x") or []):
                if isinstance(u, (int, float)) and isinstance(v, (int, float)):
                    dx = max(dx, abs(u - v))
    return f"same events (types, subtypes, times); x_k differ by <= {dx:.1e}"


def _tree(work: Path, label: str, rev: str, without: list[str], log) -> Path:
    """A git worktree of ``rev`` under ``work``, with the commits ``without`` reversed in it."""
    wt = work / (f"{label}-{rev[:12]}" + "".join(f"-no{c[:8]}" for c in without))
    if wt.exists():
        subprocess.run(["git", "worktree", "remove", "--force", str(wt)], cwd=ROOT, capture_output=True)
        if wt.exists():
            shutil.rmtree(wt)
    subprocess.run(["git", "worktree", "add", "--detach", str(wt), rev], cwd=ROOT, check=True,
                   capture_output=True)
    for c in without:
        diff = subprocess.run(["git", "diff", f"{c}^", c], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["git", "apply", "-R"], cwd=wt, input=diff, check=True, capture_output=True)
    log(f"git worktree {wt} at {rev}" + (f" without {', '.join(without)}" if without else ""))
    return wt


def f1_table(before: Path, after: Path) -> list[str]:
    """Per-class P / R / F1 of two ``evaluate --json`` summaries, side by side."""
    b, a = json.loads(before.read_text()), json.loads(after.read_text())
    out = [f"held-out accuracy (evaluate --json): before {before}, after {after} ({a['bags']} bags)",
           f"{'class':<15}{'P before':>9}{'P after':>9}{'R before':>9}{'R after':>9}{'F1 before':>10}"
           f"{'F1 after':>9}{'TP/pred/true before':>21}{'after':>14}"]
    for c in a["classes"]:
        x, y = b["classes"][c], a["classes"][c]
        out.append(f"{c:<15}{x['precision']:9.3f}{y['precision']:9.3f}{x['recall']:9.3f}{y['recall']:9.3f}"
                   f"{x['f1']:10.3f}{y['f1']:9.3f}{x['tp']:>9}/{x['n_pred']}/{x['n_true']:<6}"
                   f"{y['tp']:>8}/{y['n_pred']}/{y['n_true']}")
    out.append(f"{'mean F1':<15}{'':36}{b['mean_f1']:10.3f}{a['mean_f1']:9.3f}")
    mb, ma, sb, sa = _depth_figs(b), _depth_figs(a), _depth_figs(b, True), _depth_figs(a, True)
    out.append(f"depth change MAE, metric (no scale fitted) {mb[0]:.2f} -> {ma[0]:.2f} mm, "
               f"frame MAE {mb[1]:.2f} -> {ma[1]:.2f} mm")
    out.append(f"depth change MAE, scaled to the truth per bag (median ratio) {sb[0]:.2f} -> {sa[0]:.2f} mm, "
               f"frame MAE {sb[1]:.2f} -> {sa[1]:.2f} mm")
    return out


def _depth_figs(s: dict, scaled: bool = False) -> tuple[float, float]:
    """(change MAE, frame MAE) in mm of an ``evaluate --json`` summary.  A summary written
    before the metric figures (no ``*_scaled`` keys) held only the scaled ones, under the
    names the metric ones have now: its metric figures are unknown (NaN)."""
    nan = float("nan")
    if "depth_change_mae_mm_scaled" not in s:
        return (s.get("depth_change_mae_mm", nan), s.get("depth_mae_mm", nan)) if scaled else (nan, nan)
    sfx = "_scaled" if scaled else ""
    v = [s.get(f"depth_change_mae_mm{sfx}"), s.get(f"depth_mae_mm{sfx}")]
    return tuple(nan if x is None else float(x) for x in v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", default="/tmp/lapcam_procedures/tune")
    ap.add_argument("--bags", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--before", help="git revision of the 'before' code (default: none, after only)")
    ap.add_argument("--before-without", action="append", default=[],
                    help="commit to reverse in the 'before' worktree (repeatable): before = --before minus it")
    ap.add_argument("--after", help="git revision of the 'after' code (default: this working tree)")
    ap.add_argument("--work", default="/tmp/lapcam_bench_events")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "events_speed.txt"))
    ap.add_argument("--sizes", default="320,640", help="320 (320x240 15 fps) and/or 640 (640x480 30 fps)")
    ap.add_argument("--modes", default="w1,w2,address", help="w1, w2, address")
    ap.add_argument("--f1", nargs=2, metavar=("BEFORE_JSON", "AFTER_JSON"),
                    help="held-out accuracy of the code before and after: two 'python -m offline.events "
                         "evaluate DIR --json F' summaries, shown per class in the report")
    ap.add_argument("--note", action="append", default=[],
                    help="a line for the report's notes: what the figures cannot say (repeatable)")
    a = ap.parse_args(argv)

    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    lines: list[str] = []

    def log(msg: str) -> None:
        print(msg, flush=True)

    sizes = [s.strip() for s in a.sizes.split(",") if s.strip()]
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    bag_dirs = {}
    for s in sizes:
        d = work / f"bags_{s}_{int(a.seconds)}s"
        make_bags(Path(a.src), d, a.bags, a.seconds, hd=(s == "640"))
        bag_dirs[s] = d
    def rp(r: str) -> str:
        return subprocess.run(["git", "rev-parse", r], cwd=ROOT, check=True, capture_output=True,
                              text=True).stdout.strip()

    rev = rp(a.before) if a.before else None
    arev = rp(a.after) if a.after else None
    without = [rp(c) for c in a.before_without]
    codes = [("after", _tree(work, "after", arev, [], log) if arev else ROOT)]
    if rev:
        codes.insert(0, ("before", _tree(work, "before", rev, without, log)))
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    results = []
    for s in sizes:
        for m in modes:                      # before and after of one configuration back to back
            for name, code in codes:
                out = work / f"ev_{name}_{s}_{m}"
                r = run_parse_dir(code, bag_dirs[s], out, m, log)
                r.update(code=name, size=s)
                results.append(r)
                log(f"    {r['video_s']:.1f} s video, {r['wall_s']:.1f} s wall on {r['workers']}: "
                    f"{r['per_core']:.2f} s/s per core; tree CPU {r['cpu_tree_s']:.1f} s "
                    f"({r['video_per_cpu']:.2f} video s per CPU s); load {r['load0']:.1f}->{r['load1']:.1f}")
    # identity of the events, before vs after
    same = []
    if a.before:
        for s in sizes:
            for m in modes:
                eb = _events_of(work / f"ev_before_{s}_{m}")
                ea = _events_of(work / f"ev_after_{s}_{m}")
                same.append((s, m, eb == ea, len(eb), sum(len(v) for v in ea.values()), _compare(eb, ea)))

    size_name = {"320": "320x240 15 fps", "640": "640x480 30 fps"}
    mode_name = {"w1": "1 worker", "w2": "2 workers", "address": "--address (2 ext.)"}
    lines += [
        "lapcam event parser throughput (offline/events parse-dir)",
        f"date:     {datetime.now(timezone.utc).isoformat(timespec='seconds')}",
        f"command:  python scripts/bench_events.py --bags {a.bags} --seconds {a.seconds:g}"
        + (f" --before {a.before}" if a.before else "")
        + "".join(f" --before-without {c}" for c in a.before_without)
        + (f" --after {a.after}" if a.after else "") + f" --sizes {a.sizes} --modes {a.modes}"
        + (f" --f1 {a.f1[0]} {a.f1[1]}" if a.f1 else "") + (" --note ..." * len(a.note)),
        (f"code:     after = git worktree at {arev[:12]}" if arev else
         f"code:     after = this checkout (HEAD {head} + working tree)")
        + (f"; before = git worktree at {rev[:12]}" + (f" with {', '.join(c[:12] for c in without)} reversed"
                                                       if without else "") + " (each run with PYTHONPATH at its tree)"
           if rev else ""),
        f"data:     first {a.seconds:g} s of {a.bags} bags of {a.src} (320x240 at 15 fps, as recorded); "
        "640x480 at 30 fps: the same frames upscaled, a blended frame between each pair",
        f"machine:  nproc={os.cpu_count()}, {os.uname().machine}; cores shared with other jobs: "
        "load = 1-min load average before -> after each run",
        "runs:     parse-dir --workers 1 | --workers 2 | --address tcp://127.0.0.1:PORT (a 'dask scheduler' and "
        "a 'dask worker --nworkers 2 --nthreads 1' started by the benchmark, stopped by pid)",
        "columns:  video s / wall s / core = the map's wall time (Dask start-up excluded) x workers;",
        "          tree CPU = CPU s of parse-dir and all its Dask processes (imports and start-up included);",
        "          parse CPU = CPU s the workers spent in parse_bag and writing (parse_one's cpu_s)",
        "",
        f"{'size':<16}{'run':<20}{'code':<8}{'video s':>8}{'wall s':>8}{'v/wall/core':>12}"
        f"{'tree CPU':>9}{'v/CPU':>7}{'parse CPU':>10}{'v/pCPU':>7}  load",
    ]
    for r in results:
        lines.append(f"{size_name[r['size']]:<16}{mode_name[r['mode']]:<20}{r['code']:<8}{r['video_s']:8.1f}"
                     f"{r['wall_s']:8.1f}{r['per_core']:12.2f}{r['cpu_tree_s']:9.1f}{r['video_per_cpu']:7.2f}"
                     f"{r['parse_cpu_s']:10.1f}{r['video_per_parse_cpu']:7.2f}  {r['load0']:.1f}->{r['load1']:.1f}")
    if same:
        lines.append("")
        lines.append("events before vs after (per bag: types, subtypes, times, x_k):")
        for s, m, eq, nb, ne, how in same:
            lines.append(f"  {size_name[s]:<16}{mode_name[m]:<20}{how} ({nb} bags, {ne} events)")
    if a.f1:
        lines += [""] + f1_table(Path(a.f1[0]), Path(a.f1[1]))
    for k, note in enumerate(a.note):
        lines.append(("notes:    " if k == 0 else "          ") + note)
    text = "\n".join(lines) + "\n"
    Path(a.out).write_text(text)
    for name, code in codes:                 # the worktrees made for this run (not this checkout)
        if code != ROOT:
            subprocess.run(["git", "worktree", "remove", "--force", str(code)], cwd=ROOT, capture_output=True)
    print(text)
    return 0 if all(x[2] for x in same) else 1


if __name__ == "__main__":
    sys.exit(main())

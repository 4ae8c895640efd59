#!/usr/bin/env python3
"""Benchmark recording and replay; writes benchmarks/bags.txt.

(i) Record a simulated run with ``scripts/sim_stack.sh --duration D --record BAG``
    (640x480 at 30 fps, 100 Hz joint states, controller topics; everything the stack
    publishes). Per topic: published (the writer's DDS publication sequence numbers, as
    counted by the recorder, cross-checked with the sim's own step and frame counts),
    recorded, dropped. The recorder's CPU share (its /proc/<pid>/stat user+sys over
    wall time, and its own process_time figure), and the bag size per minute.
(ii) Replay the bag at 1x (scripts/replay.sh, commands included: the domain is
    private) into a subscriber in a separate process that notes each message's DDS
    reception time. Timing error: (receive-time delta) - (recorded delta) between
    consecutive messages, and each message's receive time against its recorded time
    (median offset removed). Target p99 < 5 ms.

    python scripts/bench_bags.py [--duration 60] [--small] [--keep DIR]

Run it on an otherwise idle machine if the figures are to mean anything: the
load average before and after is written with them.
"""
from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    """user + system time of a process (all threads), from /proc/<pid>/stat."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def machine() -> str:
    cpu = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return f"{platform.node()}: {os.cpu_count()} x {cpu}{mem}, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def cpu_times() -> list[int]:
    """The machine's /proc/stat cpu line: user nice system idle iowait irq softirq steal ..."""
    return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]


def cpu_use(a: list[int], b: list[int]) -> str:
    """Where the machine's CPU time went between two cpu_times() samples."""
    d = [y - x for x, y in zip(a, b)]
    tot = max(sum(d[:8]), 1)
    return (f"user {100 * d[0] / tot:.0f} %, nice {100 * d[1] / tot:.0f} %, system {100 * (d[2] + d[5] + d[6]) / tot:.0f} %, "
            f"idle {100 * (d[3] + d[4]) / tot:.0f} %, steal {100 * d[7] / tot:.0f} % (hypervisor)")


def pct(values, q):
    import numpy as np

    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


# ----------------------------------------------------------------------------- (ii) sink process
def sink_main(bag: str, out: str, idle_s: float, rt: int = 0) -> int:
    """Subscribe to every played topic (raw), note the DDS reception time of each message.

    ``rt`` > 0: the DDS threads (which take the reception timestamps) run SCHED_FIFO;
    the Python thread that stores them goes back to normal scheduling."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    from lapcam_nodes.bag_player import playback_qos
    from lapcam_nodes.msgtypes import get_message
    from lapcam_nodes.bag import BagReader

    reader = BagReader(bag)
    info = reader.topic_info()
    # What the bag holds, by content: live nodes publish on some of its topics too (the player's
    # own /diagnostics), and those must not count towards the played messages awaited below.
    left = Counter((topic, _key(data)) for topic, _, _, data in reader.messages() if topic != "/clock")
    if rt > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
    rclpy.init()
    node = Node("bench_sink")
    got: list[tuple[str, int, int, str]] = []
    n_bag = [0]
    foreign: set[str] = set()    # topics that had messages not from the bag

    def cb(topic, data, minfo):
        k = _key(data)
        got.append((topic, int(minfo["received_timestamp"]), time.monotonic_ns(), k))
        if left[(topic, k)] > 0:
            left[(topic, k)] -= 1
            n_bag[0] += 1
        else:
            foreign.add(topic)

    for name, ti in info.items():
        if name == "/clock":
            continue
        q = playback_qos(ti.offered_qos_profiles)
        node.create_subscription(get_message(ti.type), name, lambda d, mi, t=name: cb(t, d, mi),
                                 QoSProfile(depth=5000, reliability=q.reliability, durability=q.durability),
                                 raw=True)
    if rt > 0:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    expected = sum(ti.count for n, ti in info.items() if n != "/clock")
    # A 1 ms sleeper: a gap > 20 ms means this whole machine stalled (e.g. hypervisor steal),
    # which the report then tells apart from the player's own timing.
    stalls: list[tuple[int, int]] = []
    done = threading.Event()

    def watchdog():
        last = time.time_ns()
        while not done.is_set():
            time.sleep(0.001)
            now = time.time_ns()
            if now - last > 20_000_000:
                stalls.append((last, now))
            last = now

    threading.Thread(target=watchdog, daemon=True).start()
    last = time.monotonic()
    deadline = last + 3600
    seen = 0
    while rclpy.ok() and n_bag[0] < expected and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        if len(got) != seen:
            seen, last = len(got), time.monotonic()
        elif got and time.monotonic() - last > idle_s:
            break
    done.set()
    Path(out).write_text(json.dumps({"got": got, "stalls": stalls, "foreign": sorted(foreign)}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _children_cpu() -> float:
    """user + system seconds of all reaped child processes so far."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _key(data: bytes) -> str:
    # DDS may pad a payload to 4 bytes: compare without trailing zeros on both sides
    return hashlib.blake2b(bytes(data).rstrip(b"\0"), digest_size=12).hexdigest()


# ----------------------------------------------------------------------------- (i) record
def record(args, work: Path, env: dict) -> dict:
    bag = work / "sim_run"
    logs = work / "logs_record"
    logs.mkdir()
    cmd = ["bash", "scripts/sim_stack.sh", "--duration", str(args.duration), "--record", str(bag)]
    if args.small:
        cmd.append("--small")
    print("$", " ".join(cmd), flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(env, LAPCAM_LOGDIR=str(logs)), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    rec_pid = None
    samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sampler():
        while not stop.is_set():
            if rec_pid is not None:
                c = cpu_seconds(rec_pid)
                if c is not None:
                    samples.append((time.monotonic(), c))
            stop.wait(0.5)

    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    out_lines = []
    for line in proc.stdout:
        out_lines.append(line)
        m = re.search(r"started bag_recorder \(pid (\d+)", line)
        if m:
            rec_pid = int(m.group(1))
            rec_start = time.monotonic()
        if "[sim]" in line or "[lapcam]" in line:
            print("  " + line.rstrip(), flush=True)
    rc = proc.wait()
    stop.set()
    th.join()
    wall = time.monotonic() - t0
    if rc != 0:
        sys.exit(f"sim_stack.sh failed ({rc}):\n" + "".join(out_lines[-40:]))

    from lapcam_nodes.bag import BagReader

    sim_log = (logs / "sim.log").read_text()
    m = re.search(r"done: ([\d.]+) s simulated in ([\d.]+) s wall \(real-time factor ([\d.]+)\), (\d+) frames",
                  sim_log)
    sim_t, sim_wall, rtf, frames = float(m.group(1)), float(m.group(2)), float(m.group(3)), int(m.group(4))
    rec_log = (logs / "bag_recorder.log").read_text()
    meta = BagReader(bag).bag_metadata or {}
    stats = json.loads((meta.get("custom_data") or {})["lapcam.recorder"])
    reader = BagReader(bag)
    info = reader.topic_info()
    raw_bytes: dict[str, int] = {}
    for topic, _, _, data in reader.messages():
        raw_bytes[topic] = raw_bytes.get(topic, 0) + len(data)
    size = sum(p.stat().st_size for p in reader.files)
    t_first, t_last = reader.time_range()
    bag_minutes = (t_last - t_first) * 1e-9 / 60
    # /proc sampling: the last sample before exit vs the first after the process appeared
    proc_cpu = None
    if samples:
        w1, c1 = samples[-1]
        proc_cpu = {"cpu_s": c1, "wall_s": w1 - rec_start, "share": c1 / max(w1 - rec_start, 1e-9)}
    return dict(cmd=" ".join(cmd), bag=str(bag), wall_s=wall, sim_t=sim_t, sim_wall=sim_wall, rtf=rtf,
                frames=frames, steps=int(round(sim_t * 100)), stats=stats, info={k: v.count for k, v in info.items()},
                raw_bytes=raw_bytes, size=size, bag_minutes=bag_minutes, proc_cpu=proc_cpu,
                rec_log_tail=[ln for ln in rec_log.splitlines() if "closed bag" in ln or "recorder cpu" in ln])


# ----------------------------------------------------------------------------- (ii) replay
def replay(args, work: Path, env: dict, bag: str, rt: int = 0) -> dict:
    import numpy as np

    from lapcam_nodes.bag import BagReader

    out = work / f"sink_rt{rt}.json"
    sink_log = open(work / f"sink_rt{rt}.log", "w")
    sink = subprocess.Popen([sys.executable, __file__, "--sink", bag, str(out), str(rt)], cwd=ROOT, env=env,
                            stdout=sink_log, stderr=subprocess.STDOUT, start_new_session=True)
    cmd = ["bash", "scripts/replay.sh", bag, "--rate", "1", "--with-commands", "--wait-for", "bench_sink"]
    if rt > 0:
        cmd += ["--rt-priority", str(rt)]
    print("$", " ".join(cmd), flush=True)
    logs = work / f"logs_replay_rt{rt}"
    logs.mkdir()
    ru0, w0 = _children_cpu(), time.monotonic()
    player = subprocess.run(cmd, cwd=ROOT, env=dict(env, LAPCAM_LOGDIR=str(logs)), capture_output=True,
                            text=True, timeout=3600)
    player_cpu, player_wall = _children_cpu() - ru0, time.monotonic() - w0
    if player.returncode != 0:
        sink.kill()
        sys.exit(f"replay.sh failed:\n{player.stdout[-3000:]}\n{player.stderr[-3000:]}")
    try:
        sink.wait(120)
    except subprocess.TimeoutExpired:
        os.killpg(sink.pid, 2)
        sink.wait(20)
    sink_cpu = _children_cpu() - ru0 - player_cpu
    sink_log.close()
    res = json.loads(out.read_text())
    got, stalls = res["got"], res["stalls"]
    player_lines = [ln for ln in (player.stdout + player.stderr).splitlines()
                    if "pass 1" in ln or "publishing thread" in ln]

    # match each received message to its bag message: per topic, by content, in order
    queues: dict[tuple[str, str], list[int]] = {}
    for i, (topic, r_ns, _, key) in enumerate(got):
        queues.setdefault((topic, key), []).append(i)
    pos: dict[tuple[str, str], int] = {}
    matched = []  # (bag t, topic, recv ns)
    total = 0
    for topic, _, t_ns, data in BagReader(bag).messages():
        if topic == "/clock":
            continue
        total += 1
        k = (topic, _key(data))
        lst = queues.get(k)
        j = pos.get(k, 0)
        if lst and j < len(lst):
            matched.append((t_ns, topic, got[lst[j]][1]))
            pos[k] = j + 1
    matched.sort(key=lambda x: (x[0], x[2]))
    t = np.array([m[0] for m in matched], dtype=np.int64)
    r = np.array([m[2] for m in matched], dtype=np.int64)
    delta_err_ms = (np.diff(r) - np.diff(t)) * 1e-6
    off = (r - t) * 1e-6
    sched_err_ms = off - np.median(off)
    # messages received during a machine stall or within 150 ms after it (catching up)
    hit = np.zeros(len(r), dtype=bool)
    for a, b in stalls:
        hit |= (r >= a) & (r <= b + 150_000_000)
    clean_d = np.abs(delta_err_ms[~(hit[1:] | hit[:-1])]) if len(r) > 1 else np.array([])
    clean_s = np.abs(sched_err_ms[~hit])
    per_topic = {}
    for topic in sorted({m[1] for m in matched}):
        idx = np.array([m[1] == topic for m in matched])
        tt, rr = t[idx], r[idx]
        de = (np.diff(rr) - np.diff(tt)) * 1e-6
        per_topic[topic] = dict(n=int(idx.sum()), delta_p50=pct(np.abs(de), 50), delta_p99=pct(np.abs(de), 99),
                                sched_p99=pct(np.abs(sched_err_ms[idx]), 99))
    return dict(cmd=" ".join(cmd), played=total, received=len(got), matched=len(matched),
                foreign=res.get("foreign", []),
                delta_p50=pct(np.abs(delta_err_ms), 50), delta_p99=pct(np.abs(delta_err_ms), 99),
                delta_max=float(np.abs(delta_err_ms).max()) if len(delta_err_ms) else float("nan"),
                sched_p50=pct(np.abs(sched_err_ms), 50), sched_p99=pct(np.abs(sched_err_ms), 99),
                latency_p50=pct(off - off.min(), 50), per_topic=per_topic, player=player_lines,
                player_cpu=player_cpu, player_wall=player_wall, sink_cpu=sink_cpu,
                stalls=len(stalls), stall_ms=sum(b - a for a, b in stalls) * 1e-6,
                stall_max_ms=max((b - a for a, b in stalls), default=0) * 1e-6, excluded=int(hit.sum()),
                clean_delta_p50=pct(clean_d, 50), clean_delta_p99=pct(clean_d, 99), clean_sched_p99=pct(clean_s, 99))


# ----------------------------------------------------------------------------- report
def report(args, rec: dict, reps: list[dict], load: list[str], started: str) -> str:
    st = rec["stats"]
    lines = [
        "# Bag recording and replay benchmark (scripts/bench_bags.py)",
        f"date:     {started}",
        f"machine:  {machine()}",
        f"load avg: before {load[0]}, after recording {load[1]}, after replay {load[2]} (1/5/15 min)",
        f"command:  python scripts/bench_bags.py --duration {args.duration:g}{' --small' if args.small else ''}"
        f" --rt-priority {args.rt_priority}",
        "",
        "## (i) recording",
        f"$ {rec['cmd']}",
        f"sim: {rec['sim_t']:.2f} s simulated in {rec['sim_wall']:.1f} s wall (real-time factor {rec['rtf']:.2f}), "
        f"{rec['frames']} frames, {rec['steps']} steps; whole script {rec['wall_s']:.0f} s",
        f"machine CPU meanwhile: {rec['machine_cpu']}",
        "published = the writer's DDS publication sequence number of the last sample the recorder got",
        "(before = published before the recorder had matched the topic; dropped = sequence gaps after that)",
        "",
        f"{'topic':<34}{'published':>10}{'before':>8}{'recorded':>10}{'dropped':>9}{'lost ev':>9}"
        f"{'raw MiB':>10}   sim's own count",
    ]
    own = {"/sim/camera/image_raw": rec["frames"], "/sim/camera/camera_info": rec["frames"],
           "/joint_states": rec["steps"], "/sim/truth": rec["steps"], "/clock": rec["steps"],
           "/camera/image_raw": rec["frames"], "/camera/camera_info": rec["frames"],
           "/lapcam/tool_tip": rec["frames"]}
    dropped_total = 0
    for topic, s in st["topics"].items():
        pub = s["published"] if s["published"] is not None else "n/a"
        drop = s["dropped"] if s["dropped"] is not None else "n/a"
        dropped_total += s["dropped"] or 0
        before = s["before_subscribed"] if s["before_subscribed"] is not None else "n/a"
        lines.append(f"{topic:<34}{pub!s:>10}{before!s:>8}{s['recorded']:>10}{drop!s:>9}"
                     f"{s['lost_events']:>9}{rec['raw_bytes'].get(topic, 0) / 2**20:>10.1f}   {own.get(topic, '')}")
    pc = rec["proc_cpu"]
    size_mib = rec["size"] / 2**20
    raw_mib = sum(rec["raw_bytes"].values()) / 2**20
    lines += [
        "",
        f"messages recorded: {st['messages']}, dropped (sequence gaps): {dropped_total}",
        f"recorder CPU: {st['cpu_s']:.1f} s user+sys over {st['wall_s']:.0f} s wall = "
        f"{100 * st['cpu_share']:.1f} % of one core (recorder's process_time); "
        f"while recording {100 * st.get('recording_cpu_share', 0):.1f} %",
        (f"              /proc/<pid>/stat: {pc['cpu_s']:.1f} s over {pc['wall_s']:.0f} s = {100 * pc['share']:.1f} % "
         "(includes start-up imports)") if pc else "              /proc sampling: n/a",
        f"bag: {size_mib:.1f} MiB for {rec['bag_minutes'] * 60:.1f} s of (simulated) time = "
        f"{size_mib / max(rec['bag_minutes'], 1e-9):.0f} MiB per minute; raw CDR {raw_mib:.0f} MiB "
        f"(zstd ratio {raw_mib / max(size_mib, 1e-9):.2f})",
        "recorder log: " + " | ".join(ln.split("]: ", 1)[-1][:300] for ln in rec["rec_log_tail"]),
    ]
    for i, rep in enumerate(reps):
        how = ("normal scheduling" if not rep["rt"] else
               f"player's publishing thread and subscriber's DDS threads SCHED_FIFO {rep['rt']}")
        lines += [
            "",
            f"## (ii{'abc'[i]}) replay at 1x into a separate subscriber process, {how}",
            f"$ {rep['cmd']}",
            f"machine CPU meanwhile: {rep['machine_cpu']}",
            f"played {rep['played']} messages (all but /clock), received {rep['received']}, matched {rep['matched']}"
            + (f" (the rest: not in the bag, from live publishers on {', '.join(rep['foreign'])})"
               if rep.get("foreign") else ""),
            f"inter-message timing error |(recv delta) - (recorded delta)|: p50 {rep['delta_p50']:.3f} ms, "
            f"p99 {rep['delta_p99']:.3f} ms, max {rep['delta_max']:.1f} ms  (target p99 < 5 ms: "
            f"{'met' if rep['delta_p99'] < 5 else 'NOT met'})",
            f"schedule error |recv - recorded time - median offset|: p50 {rep['sched_p50']:.3f} ms, "
            f"p99 {rep['sched_p99']:.3f} ms",
            f"machine stalls seen by a 1 ms sleeper in the subscriber: {rep['stalls']} over 20 ms "
            f"(total {rep['stall_ms']:.0f} ms, longest {rep['stall_max_ms']:.0f} ms); without the {rep['excluded']} "
            f"messages received in them or the 150 ms after: delta p50 {rep['clean_delta_p50']:.3f} ms, "
            f"p99 {rep['clean_delta_p99']:.3f} ms; schedule p99 {rep['clean_sched_p99']:.3f} ms",
            "player: " + " | ".join(ln.split("]: ", 1)[-1] for ln in rep["player"]),
            f"CPU: player {rep['player_cpu']:.1f} s over {rep['player_wall']:.0f} s wall "
            f"({100 * rep['player_cpu'] / max(rep['player_wall'], 1e-9):.0f} % of a core, start-up included), "
            f"subscriber {rep['sink_cpu']:.1f} s",
            "",
            f"{'topic':<34}{'n':>7}{'delta p50':>11}{'delta p99':>11}{'sched p99':>11}  (ms)",
        ]
        for topic, s in rep["per_topic"].items():
            lines.append(f"{topic:<34}{s['n']:>7}{s['delta_p50']:>11.3f}{s['delta_p99']:>11.3f}"
                         f"{s['sched_p99']:>11.3f}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- sections of bags.txt
SECTION = "=== "


SIM_SECTION = "sim run recorded and replayed (python scripts/bench_bags.py)"


def write_section(path: Path, key: str, text: str) -> None:
    """Replace (or append) the section ``=== key`` of benchmarks/bags.txt, keeping the others.

    Text before the first section is the sim run's report from before there were sections;
    the sim run's section replaces it."""
    old = path.read_text() if path.exists() else ""
    parts, cur, name = [], [], None
    for line in old.splitlines(keepends=True):
        if line.startswith(SECTION):
            parts.append((name, "".join(cur)))
            cur, name = [], line[len(SECTION):].strip()
        cur.append(line)
    parts.append((name, "".join(cur)))
    body = f"{SECTION}{key}\n{text.rstrip()}\n\n"
    out, done = [], False
    for n, t in parts:
        if n is None and key == SIM_SECTION:
            continue
        if n == key:
            out.append(body)
            done = True
        elif t:
            out.append(t if t.endswith("\n\n") or not t else t.rstrip("\n") + "\n\n")
    if not done:
        out.append(body)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(out).rstrip("\n") + "\n")


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "load average: " + loadavg()


# ----------------------------------------------------------------------------- a 30 fps stream
REALDATA = Path(os.environ.get("LAPCAM_REALDATA", ROOT.parent / "shared" / "realdata"))
VIDEO = REALDATA / "cholec_smoke_1000f_256px.mp4"
JOINTS = [f"joint{i}" for i in range(1, 8)]


def camera_frames(n: int, width: int = 640, height: int = 480) -> tuple[list, str]:
    """n rgb8 frames: the real laparoscopic video (scaled to width x height) when it is
    there, else a synthetic textured pattern; and where they came from."""
    import numpy as np

    frames = []
    try:
        import cv2

        cap = cv2.VideoCapture(str(VIDEO))
        while len(frames) < n:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(np.ascontiguousarray(cv2.resize(bgr, (width, height))[:, :, ::-1]))
        cap.release()
    except ImportError:
        pass
    if len(frames) == n:
        return frames, f"{VIDEO.name} scaled to {width}x{height}"
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:height, 0:width]
    frames = [np.clip((np.sin(x / 37.0 + i / 5) * 60 + np.cos(y / 23.0) * 60 + 128)[..., None]
                      + rng.normal(0, 6, (height, width, 3)), 0, 255).astype(np.uint8) for i in range(n)]
    return frames, f"synthetic {width}x{height} pattern ({VIDEO} not found)"


def image_cdr(rgb, t_ns: int) -> bytes:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    h, w = rgb.shape[:2]
    m = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
    m.header.frame_id = "camera_optical"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.data = rgb.tobytes()
    return bytes(serialize_message(m))


def fast_msgs(k: int, t_ns: int):
    """The three 100 Hz topics of the stack at tick k: (topic, type, message)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from lapcam_msgs.msg import ControllerStatus

    js = JointState(name=JOINTS, position=[0.1 * i + 1e-3 * k for i in range(7)], velocity=[0.01 * i for i in range(7)])
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    st = ControllerStatus()
    st.header.stamp = js.header.stamp
    return [("/joint_states", "sensor_msgs/msg/JointState", js),
            ("/velocity_controller/commands", "std_msgs/msg/Float64MultiArray",
             Float64MultiArray(data=[1e-3 * (k % 50)] * 7)),
            ("/lapcam/controller/status", "lapcam_msgs/msg/ControllerStatus", st)]


def stream(seconds: float, frames: list, t0_ns: int = 1_765_000_000_000_000_000, images: bool = True):
    """(topic, type, log ns, publish ns, sequence, exact CDR) of a 30 fps camera and the
    three 100 Hz topics, in time order (CDR as DDS delivers it: exact length)."""
    from rclpy.serialization import serialize_message

    from lapcam_nodes.bag.schema import cdr_sizer, schema_text

    sizers: dict = {}
    out, seq = [], {}
    n_img = int(seconds * 30) if images else 0
    events = [(j / 30, "img", j) for j in range(n_img)] + [(k / 100, "fast", k) for k in range(int(seconds * 100))]
    for t_s, kind, i in sorted(events):
        t = t0_ns + int(t_s * 1e9)
        items = ([("/camera/image_raw", "sensor_msgs/msg/Image", None)] if kind == "img" else fast_msgs(i, t))
        for topic, typ, msg in items:
            data = image_cdr(frames[i % len(frames)], t) if msg is None else bytes(serialize_message(msg))
            if typ not in sizers:
                sizers[typ] = cdr_sizer(typ, schema_text(typ))
            data = data[:sizers[typ](data)]
            seq[topic] = seq.get(topic, 0) + 1
            out.append((topic, typ, t + 150_000, t, seq[topic], data))
    return out


# ----------------------------------------------------------------------------- own code vs rosbags
def _rosbags_qos():
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(9223372036, 854775807)
    return [Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, inf, inf,
                QosLiveliness.AUTOMATIC, inf, False)]


def write_own(path: Path, msgs, **kw) -> None:
    from lapcam_nodes.bag import BagWriter

    with BagWriter(path, **kw) as w:
        for topic, typ, t, pub, seq, data in msgs:
            if topic not in w.topics:
                w.add_topic(topic, typ)
            w.write(topic, data, t, publish_time_ns=pub, sequence=seq)


def write_rosbags(path: Path, msgs) -> None:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from lapcam_nodes.bag.schema import installed_type_hash, schema_text

    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    conns = {}
    with w:
        for topic, typ, t, _pub, _seq, data in msgs:
            c = conns.get(topic)
            if c is None:  # the same schema text and hash our writer embeds
                c = conns[topic] = w.add_connection(topic, typ, msgdef=schema_text(typ),
                                                    rihs01=installed_type_hash(typ),
                                                    offered_qos_profiles=_rosbags_qos())
            w.write(c, t, data)


def timed(fn, *a, **kw) -> tuple[float, float, object]:
    w0, c0 = time.perf_counter(), time.process_time()
    res = fn(*a, **kw)
    return time.perf_counter() - w0, time.process_time() - c0, res


def read_own_raw(bag: Path) -> int:
    from lapcam_nodes.bag import BagReader

    return sum(len(d) for _, _, _, d in BagReader(bag).messages())


def read_own_decoded(bag: Path, dynamic: bool = False) -> int:
    from lapcam_nodes.bag import BagReader

    return sum(1 for _ in BagReader(bag).decoded(dynamic=dynamic))


def read_rosbags(bag: Path, decode: bool = True) -> int:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            if decode:
                r.deserialize(raw, conn.msgtype)
            n += 1
    return n


def read_mcap_ros2(bag: Path) -> int:
    """mcap-ros2-support's decoder: what our dynamic path used before rosbags."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    n = 0
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                n += 1
    return n


def bag_facts(bag: Path, msgs) -> dict:
    """What rosbag2 (metadata.yaml) and Foxglove (MCAP summary, schemas) need, as found."""
    import yaml
    from mcap.reader import make_reader

    from lapcam_nodes.bag.schema import schema_text

    facts: dict = {}
    meta_p = bag / "metadata.yaml"
    info = yaml.safe_load(meta_p.read_text())["rosbag2_bagfile_information"] if meta_p.exists() else {}
    facts["metadata.yaml (version)"] = f"yes (v{info.get('version')})" if info else "no"
    facts["file name <bag>_0.mcap (rosbag2)"] = "yes" if (bag / f"{bag.name}_0.mcap").exists() else \
        f"no ({', '.join(p.name for p in bag.glob('*.mcap'))})"
    tops = info.get("topics_with_message_count", [])
    facts["type_description_hash in metadata.yaml"] = "yes" if tops and all(
        t["topic_metadata"].get("type_description_hash") for t in tops) else "no"
    facts["offered_qos_profiles in metadata.yaml"] = "yes" if tops and all(
        t["topic_metadata"].get("offered_qos_profiles") for t in tops) else "no"
    facts["ros_distro"] = str(info.get("ros_distro"))
    mcap_file = next(iter(sorted(bag.glob("*.mcap"))))
    with open(mcap_file, "rb") as fh:
        r = make_reader(fh)
        header = r.get_header()
        summ = r.get_summary()
        facts["MCAP profile"] = header.profile
        facts["summary: statistics + chunk indexes (Foxglove seeks by them)"] = \
            "yes" if summ and summ.statistics and summ.chunk_indexes else "no"
        schemas = list(summ.schemas.values())
        facts["schema encoding"] = ",".join(sorted({s.encoding for s in schemas}))
        facts["schema = rosbag2's full .msg text (with dependencies, comments)"] = "yes" if all(
            s.data.decode() == schema_text(s.name) for s in schemas) else "no"
        chans = list(summ.channels.values())
        facts["channel metadata: topic_type_hash"] = "yes" if all(c.metadata.get("topic_type_hash") for c in chans) else "no"
        facts["message index records"] = "yes" if any(ci.message_index_length for ci in summ.chunk_indexes) else "no"
    # chunk CRCs, publish times and sequence numbers, from the records themselves
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    n_chunks = n_crc = 0
    pubs, seqs = [], []
    with open(mcap_file, "rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                n_chunks += 1
                n_crc += rec.uncompressed_crc != 0
    with open(mcap_file, "rb") as fh:
        for _s, _c, m in make_reader(fh).iter_messages(log_time_order=False):
            pubs.append(m.publish_time)
            seqs.append(m.sequence)
    facts["chunk CRC"] = f"{n_crc} of {n_chunks} chunks" if n_chunks else "no chunks"
    facts["publish_time (DDS source time) kept"] = "yes" if sorted(pubs) == sorted(m[3] for m in msgs) else \
        "no (= log time)"
    facts["sequence (DDS publication seq) kept"] = "yes" if sorted(seqs) == sorted(m[4] for m in msgs) else \
        f"no (all {seqs[0]})" if len(set(seqs)) == 1 else "no"
    return facts


def snapshot(src: Path, dst: Path) -> None:
    """The bag folder as a SIGKILL at this moment would leave it: what the process has
    handed to the OS (page cache survives the process), nothing still in its buffers."""
    shutil.copytree(src, dst)


def count_readable(bag: Path) -> str:
    from lapcam_nodes.bag import BagEmptyError, BagError, BagReader

    try:
        return str(BagReader(bag).check(verify=True).messages)
    except BagEmptyError:
        return "0 (the .mcap file is empty)"
    except (BagError, OSError) as exc:
        return f"error: {str(exc)[-80:]}"


def rosbags_reads(bag: Path) -> str:
    try:
        return f"{read_rosbags(bag, decode=True)} messages"
    except Exception as exc:  # whatever rosbags raises on a damaged bag is the finding
        return f"fails: {type(exc).__name__}: {str(exc).splitlines()[0][:90] if str(exc) else ''}"


def compare_rosbags(args) -> str:
    """Own writer/reader vs rosbags 0.11.9 on one 30 fps 640x480 rgb8 stream (+ 3 x 100 Hz)."""
    import importlib.metadata as md

    import numpy as np

    work = Path(tempfile.mkdtemp(prefix="lapcam-bags-vs-rosbags-"))
    load0 = uptime()
    lines = []
    try:
        frames, source = camera_frames(60)
        msgs = stream(args.compare_seconds, frames)
        raw_mb = sum(len(m[5]) for m in msgs) / 1e6
        n = len(msgs)
        small = stream(args.compare_seconds, frames, images=False)
        lines += [
            f"date:     {dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"machine:  {machine()}",
            f"load:     before: {load0}",
            f"command:  python scripts/bench_bags.py --compare-rosbags --compare-seconds {args.compare_seconds:g}",
            f"versions: rosbags {md.version('rosbags')}, mcap {md.version('mcap')}, mcap-ros2-support "
            f"{md.version('mcap-ros2-support')}, zstandard {md.version('zstandard')}",
            f"stream:   {args.compare_seconds:g} s of 640x480 rgb8 at 30 fps ({source}) + /joint_states, "
            f"/velocity_controller/commands, /lapcam/controller/status at 100 Hz: {n} messages, {raw_mb:.0f} MB raw CDR",
            "          (in memory; each writer gets the same exact-length CDR; both zstd chunks, 1 MiB)",
            "",
            "## write (best of 3; CPU = process time, all threads)",
            f"{'writer':<44}{'wall s':>8}{'CPU s':>8}{'MB/s':>8}{'us CPU/msg':>12}{'x real time':>12}{'file MB':>9}",
        ]
        runs = [("own BagWriter (zstd, CRC, trim check)", lambda p, m: write_own(p, m)),
                ("own BagWriter, trim_cdr=False", lambda p, m: write_own(p, m, trim_cdr=False)),
                ("rosbags Writer (MCAP, STORAGE zstd)", write_rosbags)]
        results: dict = {}
        for rep in range(3):
            for name, fn in runs:
                p = work / f"w{rep}_{len(results)}_{abs(hash(name)) % 1000}"
                wall, cpu, _ = timed(fn, p, msgs)
                size = sum(f.stat().st_size for f in p.glob("*.mcap")) / 1e6
                best = results.get(name)
                if best is None or wall < best[0]:
                    if best is not None:
                        shutil.rmtree(best[3], ignore_errors=True)
                    results[name] = (wall, cpu, size, p)
                else:
                    shutil.rmtree(p, ignore_errors=True)
        for name, (wall, cpu, size, _) in results.items():
            lines.append(f"{name:<44}{wall:>8.2f}{cpu:>8.2f}{raw_mb / wall:>8.0f}{1e6 * cpu / n:>12.0f}"
                         f"{args.compare_seconds / wall:>12.1f}{size:>9.0f}")
        lines += ["", f"small messages only ({len(small)} x 100 Hz messages, no images), per message:"]
        for name, fn in runs:
            best = None
            for rep in range(3):
                p = work / f"s{rep}_{abs(hash(name)) % 1000}"
                wall, cpu, _ = timed(fn, p, small)
                shutil.rmtree(p, ignore_errors=True)
                best = (wall, cpu) if best is None or wall < best[0] else best
            lines.append(f"  {name:<42} {1e6 * best[0] / len(small):7.1f} us wall, {1e6 * best[1] / len(small):7.1f} us CPU")
        own_bag = results[runs[0][0]][3]
        rb_bag = results[runs[2][0]][3]

        lines += ["", "## read + decode (CPU s; every message)",
                  f"{'reader':<58}{'own bag':>16}{'rosbags bag':>16}"]
        readers = [("own BagReader.messages() (raw CDR, CRC-checked chunks)", read_own_raw),
                   ("own BagReader.decoded() (rclpy for installed types)", read_own_decoded),
                   ("own BagReader.decoded(dynamic=True) (rosbags from schema)", lambda b: read_own_decoded(b, True)),
                   ("rosbags AnyReader + deserialize", read_rosbags),
                   ("rosbags AnyReader, raw only", lambda b: read_rosbags(b, decode=False)),
                   ("mcap-ros2-support decoder (the former dynamic path)", read_mcap_ros2)]
        for name, fn in readers:
            cells = []
            for b in (own_bag, rb_bag):
                try:
                    wall, cpu, _ = timed(fn, b)
                    cells.append(f"{cpu:6.2f} ({raw_mb / wall:4.0f} MB/s)")
                except Exception as exc:  # a reader that cannot read the other's bag is a finding
                    cells.append(f"fails ({type(exc).__name__})")
            lines.append(f"{name:<58}{cells[0]:>16}{cells[1]:>16}")

        # embedded-schema decoder alone, per message type: rosbags vs mcap-ros2-support vs rclpy
        from mcap_ros2.decoder import DecoderFactory
        from rclpy.serialization import deserialize_message

        from lapcam_nodes.msgtypes import get_message
        from lapcam_nodes.bag.schema import schema_text, schema_typestore

        lines += ["", "decode one message (us; rosbags from the embedded schema vs mcap-ros2-support vs rclpy):"]
        from mcap.records import Schema as McSchema

        for typ, data in {m[1]: m[5] for m in msgs}.items():
            store = schema_typestore(typ, schema_text(typ))
            dec_mc = DecoderFactory().decoder_for("cdr", McSchema(id=1, name=typ, encoding="ros2msg",
                                                                  data=schema_text(typ).encode()))
            cls = get_message(typ)
            cells = []
            for fn in (lambda: store.deserialize_cdr(data, typ), lambda: dec_mc(data),
                       lambda: deserialize_message(data, cls)):
                reps = 20 if len(data) > 100_000 else 2000
                t0 = time.perf_counter()
                for _ in range(reps):
                    fn()
                cells.append(1e6 * (time.perf_counter() - t0) / reps)
            lines.append(f"  {typ:<36} rosbags {cells[0]:8.1f}   mcap-ros2 {cells[1]:8.1f}   rclpy {cells[2]:8.1f}")

        # CDR serialisation: rosbags vs rclpy vs the sim's own encoder (moving to lapcam_nodes/bag/cdr.py)
        lines += ["", "serialise one message (us) and byte equality:"]
        from rclpy.serialization import serialize_message
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS2_JAZZY)
        js_t = 1_765_000_000_123_456_789
        pos = [0.1 * i for i in range(7)]
        vel = [0.01 * i for i in range(7)]
        rb_js = ts.types["sensor_msgs/msg/JointState"](
            header=ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](
                sec=js_t // 10**9, nanosec=js_t % 10**9), frame_id=""),
            name=JOINTS, position=np.array(pos), velocity=np.array(vel), effort=np.array([], float))
        from sensor_msgs.msg import JointState

        rc_js = JointState(name=JOINTS, position=pos, velocity=vel)
        rc_js.header.stamp.sec, rc_js.header.stamp.nanosec = divmod(js_t, 10**9)
        sim_enc = None
        for mod in ("lapcam_nodes.bag.cdr", "sim.procedures"):
            try:
                sim_enc = getattr(__import__(mod, fromlist=["cdr_joint_state"]), "cdr_joint_state")
                sim_src = mod
                break
            except (ImportError, AttributeError):
                continue
        cands = [("rosbags serialize_cdr", lambda: bytes(ts.serialize_cdr(rb_js, "sensor_msgs/msg/JointState"))),
                 ("rclpy serialize_message", lambda: bytes(serialize_message(rc_js)))]
        if sim_enc is not None:
            cands.append((f"{sim_src}.cdr_joint_state", lambda: sim_enc(js_t, JOINTS, pos, vel)))
        outs = {}
        for name, fn in cands:
            t0 = time.perf_counter()
            for _ in range(2000):
                b = fn()
            outs[name] = b
            lines.append(f"  JointState {name:<44} {1e6 * (time.perf_counter() - t0) / 2000:7.1f} us, {len(b)} bytes")
        ref = outs["rosbags serialize_cdr"]
        for name, b in outs.items():
            if name != "rosbags serialize_cdr":
                same = "identical" if b == ref else ("identical after trimming" if b[:len(ref)] == ref else "DIFFERENT")
                lines.append(f"  {name} vs rosbags: {same}")
        if sim_enc is not None:
            mod = __import__(sim_src, fromlist=["cdr_image_rgb8", "cdr_camera_info"])
            T = ts.types
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=js_t // 10**9, nanosec=js_t % 10**9),
                                           frame_id="camera_optical")
            rgb = frames[0]
            img = T["sensor_msgs/msg/Image"](header=hdr, height=480, width=640, encoding="rgb8", is_bigendian=0,
                                             step=1920, data=rgb.reshape(-1))
            K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
            P = np.zeros((3, 4))
            P[:, :3] = K
            roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
            ci = T["sensor_msgs/msg/CameraInfo"](header=hdr, height=480, width=640, distortion_model="plumb_bob",
                                                 d=np.zeros(5), k=K.reshape(9), r=np.eye(3).reshape(9), p=P.reshape(12),
                                                 binning_x=0, binning_y=0, roi=roi)
            for typ, rb_fn, sim_fn in (
                    ("Image", lambda: bytes(ts.serialize_cdr(img, "sensor_msgs/msg/Image")),
                     lambda: mod.cdr_image_rgb8(js_t, "camera_optical", rgb)),
                    ("CameraInfo", lambda: bytes(ts.serialize_cdr(ci, "sensor_msgs/msg/CameraInfo")),
                     lambda: mod.cdr_camera_info(js_t, "camera_optical", K, 640, 480))):
                cells = []
                for fn in (rb_fn, sim_fn):
                    reps = 50 if typ == "Image" else 2000
                    t0 = time.perf_counter()
                    for _ in range(reps):
                        out = fn()
                    cells.append((1e6 * (time.perf_counter() - t0) / reps, out))
                lines.append(f"  {typ}: rosbags {cells[0][0]:7.1f} us, {sim_src} {cells[1][0]:7.1f} us: "
                             f"{'identical' if cells[0][1] == cells[1][1] else 'DIFFERENT'} bytes")
        a, b = (bytes(ts.serialize_cdr(rb_js, "sensor_msgs/msg/JointState")) for _ in range(2))
        c, d = (bytes(serialize_message(rc_js)) for _ in range(2))
        lines.append(f"  deterministic (two runs equal): rosbags {a == b}, rclpy {c == d}")

        lines += ["", "## what rosbag2 (metadata.yaml) and Foxglove (MCAP) get",
                  f"{'':<62}{'own BagWriter':>18}{'rosbags Writer':>22}"]
        fo, fr = bag_facts(own_bag, msgs), bag_facts(rb_bag, msgs)
        for k in fo:
            lines.append(f"{k:<62}{fo[k]:>18}{fr.get(k, ''):>22}")

        # a recorder killed with SIGKILL: what is on disk, 12 s into 100 Hz small topics
        lines += ["", "## SIGKILL while recording (the files as the OS holds them at that moment)"]
        from lapcam_nodes.bag import BagWriter
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        from lapcam_nodes.bag.schema import installed_type_hash

        for label, seq_msgs, secs in (("100 Hz topics only (recorder excluding the camera)", small, 12.0),
                                      ("camera + 100 Hz topics", msgs, 4.0)):
            own_p, rb_p = work / f"kill_own_{secs:g}", work / f"kill_rb_{secs:g}"
            ow = BagWriter(own_p)
            rw = Writer(rb_p, version=9, storage_plugin=StoragePlugin.MCAP)
            rw.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            rw.open()
            conns = {}
            t_start = time.monotonic()
            t_first = seq_msgs[0][2]
            written, t_last = 0, t_first
            for topic, typ, t, pub, sq, data in seq_msgs:
                if (t - t_first) * 1e-9 > secs:
                    break
                while time.monotonic() < t_start + (t - t_first) * 1e-9:  # real time
                    time.sleep(0.0005)
                if topic not in conns:
                    ow.add_topic(topic, typ)
                    conns[topic] = rw.add_connection(topic, typ, msgdef=schema_text(typ),
                                                     rihs01=installed_type_hash(typ),
                                                     offered_qos_profiles=_rosbags_qos())
                ow.write(topic, data, t, publish_time_ns=pub, sequence=sq)
                rw.write(conns[topic], t, data)
                written, t_last = written + 1, t
            snapshot(own_p, work / f"killed_own_{secs:g}")
            snapshot(rb_p, work / f"killed_rb_{secs:g}")
            ow.close()
            rw.close()
            ko, kr = work / f"killed_own_{secs:g}", work / f"killed_rb_{secs:g}"
            lines += [f"{label}, killed after {(t_last - t_first) * 1e-9:.1f} s of real-time writing "
                      f"({written} messages handed to each writer):",
                      f"  own:     metadata.yaml {'there (provisional)' if (ko / 'metadata.yaml').exists() else 'missing'}; "
                      f"own reader reads {count_readable(ko)}; rosbags reads: {rosbags_reads(ko)}",
                      f"  rosbags: metadata.yaml {'there' if (kr / 'metadata.yaml').exists() else 'missing'}; "
                      f"own reader reads {count_readable(kr)}; rosbags reads: {rosbags_reads(kr)}"]
            from lapcam_nodes.bag import recover

            for who, kb in (("own", ko), ("rosbags", kr)):
                try:
                    rep = recover(kb, work / f"rec_{who}_{secs:g}")
                    lines.append(f"  recover({who}) -> {rep.messages} messages, and rosbags then reads: "
                                 f"{rosbags_reads(work / f'rec_{who}_{secs:g}')}")
                except Exception as exc:
                    lines.append(f"  recover({who}) fails: {exc}")
        # a closed bag cut in half (a copy that ran out of disk)
        cut = work / "cut_own"
        shutil.copytree(own_bag, cut)
        mf = next(iter(cut.glob("*.mcap")))
        data = mf.read_bytes()
        mf.write_bytes(data[:len(data) // 2])
        cut_rb = work / "cut_rb"
        shutil.copytree(rb_bag, cut_rb)
        mf = next(iter(cut_rb.glob("*.mcap")))
        data = mf.read_bytes()
        mf.write_bytes(data[:len(data) // 2])
        lines += ["closed bag cut at half its size (metadata.yaml of the whole bag left beside it):",
                  f"  own bag:     own reader {count_readable(cut)}; rosbags: {rosbags_reads(cut)}",
                  f"  rosbags bag: own reader {count_readable(cut_rb)}; rosbags: {rosbags_reads(cut_rb)}"]
        lines += ["", "DDS sequence accounting (published vs recorded per topic): rosbags has no recording side "
                  "and its writer stores sequence 0 and publish_time = log_time, so it cannot carry it; kept in "
                  "lapcam_nodes/bag_recorder.py.",
                  f"load:     after: {uptime()}"]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- (iii) a real 30 fps camera
RT_TOPICS = ["/camera/image_raw", "/joint_states", "/velocity_controller/commands", "/lapcam/controller/status"]


def publisher_main(out: str, seconds: float) -> int:
    """A camera at 30 frames per wall second (640x480 rgb8, pre-serialized frames of the
    real video, stamped with the wall clock) and the stack's three 100 Hz topics, on
    absolute deadlines. Starts once the recorder has subscribed to all four topics;
    writes what it published and how late."""
    import struct

    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray

    from lapcam_msgs.msg import ControllerStatus
    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS

    frames, source = camera_frames(60)
    cdr = [image_cdr(f, 0) for f in frames]
    rclpy.init()
    node = Node("bench_camera")
    types = {"/camera/image_raw": (Image, SENSOR_QOS), "/joint_states": (JointState, RELIABLE_QOS),
             "/velocity_controller/commands": (Float64MultiArray, RELIABLE_QOS),
             "/lapcam/controller/status": (ControllerStatus, RELIABLE_QOS)}
    pubs = {t: node.create_publisher(c, t, q) for t, (c, q) in types.items()}
    deadline = time.monotonic() + 60
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        if time.monotonic() > deadline:
            print("no recorder subscribed within 60 s", file=sys.stderr)
            return 2
        rclpy.spin_once(node, timeout_sec=0.05)
    count = {t: 0 for t in pubs}
    nbytes = {t: 0 for t in pubs}
    late_img, late_fast = [], []
    t0, c0 = time.monotonic(), time.process_time()
    j = k = 0
    while True:
        t_img, t_fast = t0 + j / 30, t0 + k / 100
        nxt = min(t_img, t_fast)
        if nxt - t0 >= seconds:
            break
        now = time.monotonic()
        if nxt > now:
            time.sleep(nxt - now)
        now = time.monotonic()
        if t_img <= now:
            buf = bytearray(cdr[j % len(cdr)])
            struct.pack_into("<iI", buf, 4, *divmod(time.time_ns(), 1_000_000_000))
            data = bytes(buf)
            pubs["/camera/image_raw"].publish(data)
            count["/camera/image_raw"] += 1
            nbytes["/camera/image_raw"] += len(data)
            late_img.append(time.monotonic() - t_img)
            j += 1
        if t_fast <= now:
            for topic, _typ, msg in fast_msgs(k, time.time_ns()):
                pubs[topic].publish(msg)
                count[topic] += 1
            late_fast.append(time.monotonic() - t_fast)
            k += 1
    wall, cpu = time.monotonic() - t0, time.process_time() - c0
    for t, p in pubs.items():
        if t != "/camera/image_raw":
            p.wait_for_all_acked(Duration(seconds=10))
    li, lf = np.array(late_img) * 1e3, np.array(late_fast) * 1e3
    # bytes of the small topics: one serialized sample each
    from rclpy.serialization import serialize_message

    for topic, _typ, msg in fast_msgs(0, 0):
        nbytes[topic] = count[topic] * len(serialize_message(msg))
    Path(out).write_text(json.dumps(dict(
        count=count, bytes=nbytes, wall_s=wall, cpu_s=cpu, source=source, fps=count["/camera/image_raw"] / wall,
        img_late_p50=float(np.percentile(li, 50)), img_late_p99=float(np.percentile(li, 99)),
        img_late_max=float(li.max()), img_late_over_frame=int((li > 1000 / 30).sum()),
        fast_late_p99=float(np.percentile(lf, 99)), fast_late_over_tick=int((lf > 10).sum()))))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def realtime_phase(name: str, seconds: float, work: Path, env: dict, params: list[str], level: int) -> dict:
    """One recording of the 30 fps stream: publisher and recorder processes (both started
    with NodeProcess on the private domain, stopped by their id)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from lapcam_nodes.bag import BagReader
    from lapcam_nodes.common import diagnostic_values
    from lapcam_nodes.launch import NodeProcess

    logs = work / f"logs_{name}"
    logs.mkdir()
    bag = work / name
    tl = "[" + ", ".join(f"'{t}'" for t in RT_TOPICS) + "]"
    rec_args = ["-p", f"output:={bag}", "-p", f"topics:={tl}", "-p", "compression:=zstd",
                "-p", f"compression_level:={level}"]
    for p in params:
        rec_args += ["-p", p]
    cmd = "python -m lapcam_nodes.bag_recorder --ros-args " + " ".join(
        f'"{a}"' if " " in a else a for a in rec_args)
    print(f"[{name}] $ {cmd}", flush=True)
    rec = NodeProcess.module("lapcam_nodes.bag_recorder", rec_args, env, logs, "bag_recorder")
    pub_out = work / f"pub_{name}.json"
    pub = NodeProcess([sys.executable, __file__, "--publisher", str(pub_out), str(seconds)], env, logs, "publisher")
    rss: list[tuple[float, float]] = []
    cpu_samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sampler():
        t0 = time.monotonic()
        while not stop.is_set():
            r, c = rss_mb(rec.proc.pid), cpu_seconds(rec.proc.pid)
            if r is not None:
                rss.append((time.monotonic() - t0, r))
            if c is not None:
                cpu_samples.append((time.monotonic(), c))
            stop.wait(1.0)

    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    c0 = cpu_times()
    load0 = uptime()
    try:
        rc = pub.proc.wait(seconds + 180)
        c1 = cpu_times()
        load1 = uptime()
        if rc != 0:
            sys.exit(f"publisher failed ({rc}):\n{pub.log()[-3000:]}\n{rec.log()[-2000:]}")
        res = json.loads(pub_out.read_text())
        total = sum(res["count"].values())
        # wait for the recorder to have taken and written what arrived (its /diagnostics)
        os.environ.update(env)
        rclpy.init()
        node = Node("bench_watch")
        last: dict = {}
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: last.update(diagnostic_values(m, "/bag_recorder") or {}), 10)
        t_end, seen, still = time.monotonic() + 120, None, 0
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.2)
            if "received" in last:
                got = int(last["received"]) + int(last.get("dropped", 0))
                key = (last["received"], last["messages"], last.get("queued_mb"))
                if got >= total and float(last.get("queued_mb", 0)) == 0.0:
                    break
                still = still + 1 if key == seen else 0
                seen = key
                if still > 25 and float(last.get("queued_mb", 0)) == 0.0:
                    break  # nothing more arrives (lost in DDS): stop waiting
        node.destroy_node()
        rclpy.shutdown()
    finally:
        rc_rec = rec.stop(signal.SIGINT, timeout=120)
        if pub.alive():
            pub.stop()
        stop.set()
        th.join()
    rec_log = rec.log_path.read_text(errors="replace")
    if rc_rec != 0:
        sys.exit(f"recorder failed ({rc_rec}):\n{rec_log[-3000:]}")
    reader = BagReader(bag)
    meta = reader.bag_metadata or {}
    stats = json.loads((meta.get("custom_data") or {})["lapcam.recorder"])
    size = sum(p.stat().st_size for p in reader.files)
    t_first, t_last = reader.time_range()
    proc_cpu = None
    if len(cpu_samples) > 2:
        (wa, ca), (wb, cb) = cpu_samples[1], cpu_samples[-1]
        proc_cpu = (cb - ca) / max(wb - wa, 1e-9)
    return dict(name=name, seconds=seconds, cmd=cmd, pub=res, stats=stats, size=size,
                minutes=(t_last - t_first) * 1e-9 / 60 if t_first is not None else 0.0,
                info={k: v.count for k, v in reader.topic_info().items()}, rss=rss, proc_cpu=proc_cpu,
                machine_cpu=cpu_use(c0, c1), load=(load0, load1),
                log_tail=[ln.split("]: ", 1)[-1][:400] for ln in rec_log.splitlines()
                          if "closed bag" in ln or "recorder cpu" in ln or "not drained" in ln])


def realtime_report(ph: dict, title: str) -> list[str]:
    pub, st = ph["pub"], ph["stats"]
    q = st.get("queue", {})
    lines = [
        f"## {title}",
        f"$ {ph['cmd']}",
        f"load:      start {ph['load'][0]}",
        f"           end   {ph['load'][1]}",
        f"machine CPU meanwhile: {ph['machine_cpu']}",
        f"publisher: {pub['count']['/camera/image_raw']} frames in {pub['wall_s']:.1f} s wall = {pub['fps']:.2f} fps "
        f"({pub['source']}); frame lateness p50 {pub['img_late_p50']:.1f} ms, p99 {pub['img_late_p99']:.1f} ms, "
        f"max {pub['img_late_max']:.0f} ms, {pub['img_late_over_frame']} frames over one frame period late; "
        f"100 Hz ticks over 10 ms late: {pub['fast_late_over_tick']}; publisher CPU "
        f"{100 * pub['cpu_s'] / pub['wall_s']:.0f} % of a core",
        "",
        f"{'topic':<32}{'published':>10}{'received':>10}{'recorded':>10}{'DDS gaps':>10}{'queue drop':>11}"
        f"{'before':>8}{'MB raw':>9}   in bag",
    ]
    drops = 0
    for topic in RT_TOPICS:
        s = st["topics"].get(topic, {})
        drops += (s.get("dropped") or 0) + s.get("queue_dropped", 0) + s.get("write_failed", 0)
        n_pub = pub["count"][topic]
        missing = n_pub - s.get("recorded", 0)
        lines.append(f"{topic:<32}{n_pub:>10}{s.get('received', 0):>10}{s.get('recorded', 0):>10}"
                     f"{s.get('dropped')!s:>10}{s.get('queue_dropped', 0):>11}{s.get('before_subscribed')!s:>8}"
                     f"{pub['bytes'][topic] / 1e6:>9.1f}   {s.get('recorded_as', topic)}"
                     f"{'' if not missing else f'  (published - recorded = {missing})'}")
    raw = sum(pub["bytes"].values()) / 1e6
    minutes = pub["wall_s"] / 60
    rss = [r for _, r in ph["rss"]]
    half = len(rss) // 2
    share = st.get("recording_cpu_share") or st.get("cpu_share") or 0
    lines += [
        "",
        f"published vs recorded: {sum(pub['count'].values())} published, {st['messages']} recorded; "
        f"drops (DDS gaps + queue + failed): {drops}",
        f"recorder CPU: {100 * share:.1f} % of one core while recording (its process_time over wall)"
        + (f"; /proc/<pid>/stat: {100 * ph['proc_cpu']:.1f} %" if ph["proc_cpu"] is not None else ""),
        f"data: {raw / minutes:.0f} MB per minute raw CDR published; bag {ph['size'] / 1e6 / max(ph['minutes'], 1e-9):.0f} MB per "
        f"minute on disk ({ph['size'] / 1e6:.0f} MB for {ph['minutes'] * 60:.0f} s)"
        + (f"; written after the image encoder {q.get('bytes_written', 0) / 1e6 / max(ph['minutes'], 1e-9):.0f} MB per minute"
           if any(s.get("recorded_as", t) != t for t, s in st["topics"].items()) else ""),
        f"write queue: peak {q.get('peak_queued_bytes', 0) / 2**20:.1f} MiB / {q.get('peak_queued_messages', 0)} messages; "
        f"recorder RSS (sampled each second) first {rss[0]:.0f} MiB, max {max(rss):.0f} MiB, "
        f"max in the first half {max(rss[:half] or rss):.0f} MiB, in the second half {max(rss[half:] or rss):.0f} MiB, "
        f"at the end {rss[-1]:.0f} MiB" if rss else "write queue: n/a",
        "recorder log: " + " | ".join(ph["log_tail"]),
    ]
    return lines


def realtime(args, env: dict) -> str:
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="lapcam-bench-rt-"))
    work.mkdir(parents=True, exist_ok=True)
    lines = [f"date:     {dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
             f"machine:  {machine()}",
             f"command:  python scripts/bench_bags.py --realtime --realtime-seconds {args.realtime_seconds:g} "
             f"--slow-seconds {args.slow_seconds:g} --slow-mbps {args.slow_mbps:g} --compressed-seconds "
             f"{args.compressed_seconds:g} --zstd-level {args.zstd_level}",
             f"niceness: {os.nice(0)} (publisher and recorder inherit it)",
             "stream:   a publisher process (scripts/bench_bags.py --publisher) sends 640x480 rgb8 at 30 frames per "
             "wall second (best effort, sensor QoS) and /joint_states, /velocity_controller/commands, "
             "/lapcam/controller/status at 100 Hz (reliable), on absolute deadlines; the real recorder node records "
             "them (zstd chunks); published = the publisher's own count",
             ""]
    try:
        phases = [("main", args.realtime_seconds, [],
                   f"(a) {args.realtime_seconds / 60:g} min at 30 fps, raw images, zstd level {args.zstd_level}")]
        if args.slow_seconds > 0:
            phases.append(("slow_disk", args.slow_seconds,
                           [f"write_limit_mbps:={args.slow_mbps:g}", f"queue_max_mb:={args.slow_queue_mb:g}"],
                           f"(b) disk slower than the stream: writes capped at {args.slow_mbps:g} MB/s "
                           f"(stream 28 MB/s), queue {args.slow_queue_mb:g} MiB, {args.slow_seconds:g} s"))
        if args.compressed_seconds > 0:
            phases.append(("compressed", args.compressed_seconds,
                           ["compress:=['/camera/image_raw']", "compress_format:=jpeg"],
                           f"(c) camera recorded as sensor_msgs/CompressedImage (JPEG q80, as image_transport), "
                           f"{args.compressed_seconds:g} s"))
        for name, secs, params, title in phases:
            ph = realtime_phase(name, secs, work, env, params, args.zstd_level)
            lines += realtime_report(ph, title) + [""]
            if not args.keep:
                shutil.rmtree(work / name, ignore_errors=True)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return "\n".join(lines)


def main() -> int:
    if len(sys.argv) >= 2 and sys.argv[1] == "--publisher":
        return publisher_main(sys.argv[2], float(sys.argv[3]))
    if len(sys.argv) >= 2 and sys.argv[1] == "--sink":
        return sink_main(sys.argv[2], sys.argv[3], idle_s=5.0, rt=int(sys.argv[4]) if len(sys.argv) > 4 else 0)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds to record (60)")
    ap.add_argument("--small", action="store_true", help="320x240 instead of 640x480")
    ap.add_argument("--keep", help="keep the bags and logs in this new folder")
    ap.add_argument("--replay-only", metavar="BAG", help="skip (i): only replay BAG and print (ii)")
    ap.add_argument("--rt-priority", type=int, default=10,
                    help="also replay with the player's publishing thread and the subscriber's DDS threads "
                         "under SCHED_FIFO at this priority (0: skip)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "bags.txt"))
    ap.add_argument("--compare-rosbags", action="store_true",
                    help="only compare the own bag code with rosbags on a 30 fps 640x480 stream (no DDS)")
    ap.add_argument("--compare-seconds", type=float, default=20.0, help="length of that stream (20 s)")
    ap.add_argument("--realtime", action="store_true",
                    help="only (iii): a real 30 fps camera + 100 Hz topics recorded by the recorder node")
    ap.add_argument("--realtime-seconds", type=float, default=300.0, help="length of (iii a) (300 s)")
    ap.add_argument("--slow-seconds", type=float, default=60.0, help="(iii b) slow disk phase (60 s; 0: skip)")
    ap.add_argument("--slow-mbps", type=float, default=10.0, help="write cap of the slow disk phase (10 MB/s)")
    ap.add_argument("--slow-queue-mb", type=float, default=128.0, help="write queue in the slow disk phase (MiB)")
    ap.add_argument("--compressed-seconds", type=float, default=60.0,
                    help="(iii c) CompressedImage phase (60 s; 0: skip)")
    ap.add_argument("--zstd-level", type=int, default=1, help="the recorder's compression_level (1, its default)")
    args = ap.parse_args()
    if args.realtime:
        from lapcam_nodes.launch import claim_domain_id, ros_env

        env = ros_env(claim_domain_id())
        env.pop("LAPCAM_LOGDIR", None)
        text = realtime(args, env)
        write_section(Path(args.out), f"recorder at a real 30 fps, zstd level {args.zstd_level} "
                      f"(python scripts/bench_bags.py --realtime --zstd-level {args.zstd_level})", text)
        print(text)
        return 0
    if args.compare_rosbags:
        text = compare_rosbags(args)
        write_section(Path(args.out), "own bag code vs rosbags (python scripts/bench_bags.py --compare-rosbags)", text)
        print(text)
        return 0
    from lapcam_nodes.launch import claim_domain_id, ros_env

    env = ros_env(claim_domain_id())
    env.pop("LAPCAM_LOGDIR", None)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="lapcam-bench-bags-"))
    work.mkdir(parents=True, exist_ok=bool(not args.keep))
    started = dt.datetime.now().astimezone().isoformat(timespec="seconds")
    load = [loadavg()]
    if args.replay_only:
        try:
            c0 = cpu_times()
            rep = replay(args, work, env, str(Path(args.replay_only).resolve()), args.rt_priority)
            rep["machine_cpu"] = cpu_use(c0, cpu_times())
        finally:
            if not args.keep:
                shutil.rmtree(work, ignore_errors=True)
        print(json.dumps({k: v for k, v in rep.items() if k != "per_topic"}, indent=1))
        return 0
    try:
        c0 = cpu_times()
        rec = record(args, work, env)
        c1 = cpu_times()
        rec["machine_cpu"] = cpu_use(c0, c1)
        load.append(loadavg())
        reps = []
        for rt in (0, args.rt_priority):
            if rt == 0 and reps:
                continue
            c2 = cpu_times()
            rep = replay(args, work, env, rec["bag"], rt)
            rep["machine_cpu"] = cpu_use(c2, cpu_times())
            rep["rt"] = rt
            reps.append(rep)
        load.append(loadavg())
        text = report(args, rec, reps, load, started)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    write_section(Path(args.out), SIM_SECTION, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

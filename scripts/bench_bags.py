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
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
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

    from lapcam_nodes.bag_player import _qos
    from lapcam_nodes.msgtypes import get_message
    from lapcam_nodes.bag import BagReader

    info = BagReader(bag).topic_info()
    if rt > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
    rclpy.init()
    node = Node("bench_sink")
    got: list[tuple[str, int, int, str]] = []

    def cb(topic, data, minfo):
        got.append((topic, int(minfo["received_timestamp"]), time.monotonic_ns(), _key(data)))

    for name, ti in info.items():
        if name == "/clock":
            continue
        q = _qos(ti.offered_qos_profiles)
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
    while rclpy.ok() and len(got) < expected and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        if len(got) != seen:
            seen, last = len(got), time.monotonic()
        elif got and time.monotonic() - last > idle_s:
            break
    done.set()
    Path(out).write_text(json.dumps({"got": got, "stalls": stalls}))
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
            f"played {rep['played']} messages (all but /clock), received {rep['received']}, matched {rep['matched']}",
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


def main() -> int:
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
    args = ap.parse_args()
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
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Parse many bags in parallel with Dask (local processes, or a distributed cluster).

``parse_dir(DIR, out_dir, workers=N)`` starts a ``distributed.LocalCluster`` of N
single-threaded worker processes bound to 127.0.0.1 (the scheduler's HTTP endpoint
on 127.0.0.1 at a free port, no dashboard), or connects to
an existing scheduler when ``address`` ("tcp://host:port") is given, maps
``parse_one`` over the bags and shows a tqdm progress bar as they complete.  Each
bag gives ``<out_dir>/<name>.events.json`` and ``<name>.signals.npz``; a bag that
fails (truncated, no images) is reported in the summary, the others go on.
Every worker uses one OpenCV thread, so N workers use N cores.  Each worker imports the
parser once before the map starts (``warm_worker``), which also undoes the nanny's
malloc setting that made every frame-sized array a fresh mmap (``_heap_allocations``).
"""
from __future__ import annotations

import importlib
import logging
import os
import time
import traceback
from pathlib import Path
from typing import Any, Sequence

__all__ = ["parse_one", "parse_dir", "default_out_dir", "warm_worker"]


def default_out_dir(directory: str | Path) -> Path:
    return Path(directory) / "events"


def parse_one(bag: str, out_dir: str, params: dict[str, Any] | None = None,
              allow_truncated: bool = False, skip_existing: bool = False) -> dict[str, Any]:
    """Parse one bag and write its results; returns a summary dict (never raises)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    cv2.setNumThreads(1)
    from .params import EventParams
    from .parse import EventParseError, parse_bag, write_result

    name = Path(bag).name
    out_json = Path(out_dir) / f"{name}.events.json"
    out_npz = Path(out_dir) / f"{name}.signals.npz"
    if skip_existing and out_json.is_file() and out_npz.is_file():
        return {"bag": bag, "name": name, "ok": True, "skipped": True}
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        res = parse_bag(bag, EventParams.from_dict(params), allow_truncated=allow_truncated)
        write_result(res, out_json, out_npz)
        return {"bag": bag, "name": name, "ok": True, "events": len(res.events),
                "frames": res.info["frames"], "video_s": res.info["duration_s"] + 1.0 / res.info["fps"],
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "host": os.uname().nodename, "pid": os.getpid()}
    except EventParseError as exc:
        return {"bag": bag, "name": name, "ok": False, "error": str(exc)}
    except Exception as exc:  # a bug must not take the other bags down; report it
        return {"bag": bag, "name": name, "ok": False,
                "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _heap_allocations() -> bool:
    """Let glibc serve the parser's frame-sized arrays from the heap again (Linux/glibc;
    False elsewhere).  Why: Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536,
    which fixes the mmap threshold at 128 KiB, so every array of a frame (350 KiB to 3.7 MB)
    is mmap'ed and its pages faulted in afresh: 13 -> 22 ms a frame.  Arrays up to 32 MiB
    come from the heap, which keeps up to 64 MiB free at its top."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3          # malloc.h
    return bool(libc.mallopt(m_mmap_threshold, 32 << 20)) and bool(libc.mallopt(m_trim_threshold, 64 << 20))


def warm_worker() -> int:
    """Import everything ``parse_one`` uses, once per worker process, before the bags are
    handed out (part of the workers' start-up, like the cluster's own).  Why: SciPy's signal
    package, OpenCV, rclpy's serialization and Pinocchio take about a second to import, and
    the arm's kinematic model 0.1 s to build; the first bag of every worker paid it inside
    its parse time.  Returns the worker's pid."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    cv2.setNumThreads(1)
    _heap_allocations()
    for mod in ("rclpy.serialization",            # each bag's first messages are checked with it
                "lapcam_nodes.core.kinematics",   # camera poses for the parallax depth
                "lapcam_nodes.image_codec", "offline.events.parse", "offline.events.depth",
                "offline.events.kinematic_depth"):
        importlib.import_module(mod)
    from rclpy.type_support import check_for_type_support
    from sensor_msgs.msg import CameraInfo, Image, JointState

    for cls in (Image, CameraInfo, JointState):     # loads the C type support once
        check_for_type_support(cls)
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from offline.events.kinematic_depth import pose_source

    pose_source(None, ScopeKinematics().joint_names)   # the default arm's model (bags name its joints)
    return os.getpid()


def parse_dir(directory: str | Path, out_dir: str | Path | None = None, workers: int = 1,
              address: str | None = None, params: Any = None, allow_truncated: bool = False,
              progress: bool = True, skip_existing: bool = False,
              bags: Sequence[str | Path] | None = None) -> dict[str, Any]:
    """Parse every bag under ``directory`` (or the given ``bags``); returns a summary."""
    from tqdm import tqdm

    from .params import EventParams
    from .parse import find_bags

    bag_list = [str(b) for b in (bags if bags is not None else find_bags(directory))]
    out = Path(out_dir) if out_dir is not None else default_out_dir(directory)
    out.mkdir(parents=True, exist_ok=True)
    pd = (params if isinstance(params, EventParams) else EventParams.from_dict(params)).to_dict() \
        if params is not None else None
    if workers < 1:
        raise ValueError("workers must be >= 1")
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    if not bag_list:
        return {"bags": 0, "ok": 0, "failed": [], "results": [], "wall_s": 0.0, "out_dir": str(out)}
    from distributed import Client, LocalCluster, as_completed

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    if address:
        client = Client(address, timeout="20s")
        n_cores = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()) or workers
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               # the scheduler's small HTTP endpoint: localhost, any free port
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               silence_logs=logging.ERROR)
        client = Client(cluster)
        n_cores = workers
    try:
        client.run(warm_worker)        # imports on every worker first (start-up, not parse time)
        t_start = time.perf_counter()
        futs = [client.submit(parse_one, b, str(out), pd, allow_truncated, skip_existing,
                              key=f"parse-{i}-{Path(b).name}", pure=False)
                for i, b in enumerate(bag_list)]
        with tqdm(total=len(futs), desc="parsing bags", unit="bag", disable=not progress) as bar:
            for f in as_completed(futs):
                r = f.result()
                results.append(r)
                bar.set_postfix_str(r["name"] + ("" if r["ok"] else " FAILED"))
                bar.update(1)
        wall_map = time.perf_counter() - t_start
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    results.sort(key=lambda r: r["name"])
    video = sum(r.get("video_s", 0.0) for r in results if r["ok"] and not r.get("skipped"))
    cpu = sum(r.get("cpu_s", 0.0) for r in results if r["ok"] and not r.get("skipped"))
    return {
        "cpu_s": cpu,   # CPU seconds the workers spent parsing (process time, each bag's worker)
        "bags": len(bag_list), "ok": sum(r["ok"] for r in results),
        "failed": [r for r in results if not r["ok"]], "results": results,
        "workers": n_cores, "wall_s": time.perf_counter() - t0, "map_wall_s": wall_map,
        "video_s": video,
        "video_s_per_wall_s": video / wall_map if wall_map > 0 else float("nan"),
        "video_s_per_wall_s_per_core": video / wall_map / n_cores if wall_map > 0 else float("nan"),
        "out_dir": str(out),
    }

"""``python -m offline.events parse | parse-dir | evaluate | tune``.

  parse BAG_OR_VIDEO [--out events.json] [--signals signals.npz] [--allow-truncated]
  parse-dir DIR [--out-dir DIR/events] [--workers N] [--address tcp://host:port] [--skip-existing]
  evaluate DIR [--events-dir DIR/events] [--redetect] [--workers N] [--json summary.json]
  tune DIR [--events-dir DIR/events] [--out params.json] [--classes depth,...]
  redetect DIR [--events-dir DIR/events]
  train-detector DIR [DIR ...] [--seeds 0-7] [--out offline/events/models/interaction_tcn.pt] [--cv K]

Every subcommand takes ``--params PARAMS.json`` (an EventParams.to_dict(), or the
subset of it to change).  Errors print one line ``error: ...`` and exit 2.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any, Sequence

__all__ = ["main"]

VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".webm"}


def _params(path: str | None):
    from .params import EventParams

    if not path:
        return EventParams()
    d = json.loads(Path(path).read_text())
    d = d.get("params", d)
    return EventParams.from_dict(d)


def _summary_line(res) -> str:
    from collections import Counter

    c = Counter(e.type for e in res.events)
    i = res.info
    return (f"{res.source}: {i['frames']} frames, {i['duration_s']:.1f} s at {i['fps']:.1f} fps, "
            f"{i['wall_s']:.1f} s wall ({i['video_s_per_wall_s']:.2f} s of video per s); events: "
            + (", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "none"))


def cmd_parse(a: argparse.Namespace) -> int:
    from .parse import parse_bag, parse_video, write_result

    p = _params(a.params)
    src = Path(a.source)
    if src.is_file() and src.suffix.lower() in VIDEO_SUFFIXES:
        res = parse_video(src, p, fps=a.fps)
    else:
        res = parse_bag(src, p, allow_truncated=a.allow_truncated)
    out = Path(a.out) if a.out else None
    if out is None:
        from .parse import result_to_json
        json.dump(result_to_json(res), sys.stdout, indent=1)
        sys.stdout.write("\n")
        if a.signals:
            res.signals.save(a.signals)
    else:
        write_result(res, out, a.signals)
    print(_summary_line(res), file=sys.stderr)
    for e in res.events:
        print(f"  {e.type:<14}{e.subtype:<10}{e.t_s:8.2f} - {e.t_e:8.2f} s", file=sys.stderr)
    return 0


def cmd_parse_dir(a: argparse.Namespace) -> int:
    from .parallel import parse_dir

    s = parse_dir(a.dir, a.out_dir, workers=a.workers, address=a.address, params=_params(a.params),
                  allow_truncated=a.allow_truncated, progress=not a.no_progress,
                  skip_existing=a.skip_existing)
    for r in s["failed"]:
        print(f"error: {r['name']}: {r['error']}", file=sys.stderr)
    print(f"{s['ok']}/{s['bags']} bags parsed into {s['out_dir']}; {s['video_s']:.1f} s of video in "
          f"{s.get('map_wall_s', 0.0):.1f} s wall on {s.get('workers', a.workers)} worker(s): "
          f"{s.get('video_s_per_wall_s', float('nan')):.2f} s/s, "
          f"{s.get('video_s_per_wall_s_per_core', float('nan')):.2f} s/s per core")
    if a.json:
        Path(a.json).write_text(json.dumps(s, indent=1, default=str))
    return 0 if not s["failed"] else 1


def evaluate_dir(directory: str | Path, events_dir: str | Path | None = None, params=None,
                 redetect: bool = False, workers: int = 1, address: str | None = None,
                 parse_missing: bool = True, progress: bool = False) -> dict[str, Any]:
    """Evaluate every bag with a truth.json under ``directory`` (parsing missing ones)."""
    import numpy as np

    from .evaluate import evaluate_bag, load_truth, summarize
    from .parallel import default_out_dir, parse_dir
    from .parse import detect_events, find_bags, load_events
    from .signals import Signals

    directory = Path(directory)
    ev_dir = Path(events_dir) if events_dir else default_out_dir(directory)
    bags = [b for b in find_bags(directory) if (b / "truth.json").is_file()]
    missing = [b for b in bags if not (ev_dir / f"{b.name}.events.json").is_file()
               or not (ev_dir / f"{b.name}.signals.npz").is_file()]
    if missing and parse_missing:
        parse_dir(directory, ev_dir, workers=workers, address=address, params=params,
                  progress=progress, bags=missing)
    evals = []
    per_bag = []
    for b in bags:
        jp, npz = ev_dir / f"{b.name}.events.json", ev_dir / f"{b.name}.signals.npz"
        if not jp.is_file():
            per_bag.append({"bag": b.name, "error": "not parsed"})
            continue
        truth = load_truth(b)
        events, doc = load_events(jp)
        sig = Signals.load(npz) if npz.is_file() else None
        if redetect and sig is not None:
            events = detect_events(sig, params)
        t0 = float(doc["info"].get("t0", 0.0))
        dur = float(truth.get("duration", np.inf))
        offset = t0 if t0 <= dur + 1.0 else 0.0   # sim clock from ~0: truth is on the bag clock
        z_used, z_source = None, "image"
        if sig is not None:
            from .depth import depth_signal
            from .params import EventParams as _EP

            pp = params or _EP()
            lz, z_source, _ = depth_signal(sig, pp.depth, pp.signals.urdf_path, pp.signals.depth_cutoff_hz,
                                           pp.signals.depth_filter_order)
            z_used = np.exp(lz)      # metres for "parallax" / "fused", relative for "image"
        e = evaluate_bag(events, truth, b.name, sig.t if sig is not None else None, z_used, t_offset=offset,
                         z_source=z_source)
        evals.append(e)
        per_bag.append({"bag": b.name, "seed": truth.get("seed"),
                        "classes": {c: v.as_dict() for c, v in e.classes.items()},
                        "depth_source": e.depth_source, "depth_metric": e.depth_metric,
                        "depth_mae_mm": e.depth_mae_mm, "depth_change_abs_err_mm": e.depth_change_abs_err_mm,
                        "depth_scale": e.depth_scale, "depth_mae_mm_scaled": e.depth_mae_mm_scaled,
                        "depth_change_abs_err_mm_scaled": e.depth_change_abs_err_mm_scaled})
    s = summarize(evals)
    s["per_bag"] = per_bag
    s["events_dir"] = str(ev_dir)
    return s


def cmd_evaluate(a: argparse.Namespace) -> int:
    from .evaluate import format_table

    s = evaluate_dir(a.dir, a.events_dir, _params(a.params), redetect=a.redetect, workers=a.workers,
                     address=a.address, parse_missing=not a.no_parse, progress=not a.no_progress)
    if s["bags"] == 0:
        print(f"error: no parsed bag with a truth.json under {a.dir}", file=sys.stderr)
        return 2
    print(format_table(s))
    if a.json:
        Path(a.json).write_text(json.dumps(s, indent=1, default=float))
    return 0


def cmd_tune(a: argparse.Namespace) -> int:
    from .tune import CLASSES, tune_dir

    best, report = tune_dir(a.dir, a.events_dir, _params(a.params),
                            classes=tuple(a.classes.split(",")) if a.classes else CLASSES)
    Path(a.out).write_text(json.dumps({"params": best.to_dict(), "report": report}, indent=1, default=float))
    for c, r in report.items():
        print(f"{c:<14} " + (r["skipped"] if "skipped" in r else f"F1 {r['f1']:.3f}  {r['changes']}"))
    print(f"wrote {a.out}")
    return 0


def cmd_redetect(a: argparse.Namespace) -> int:
    from collections import Counter

    from .parse import redetect_file

    ev_dir = Path(a.events_dir) if a.events_dir else Path(a.dir) / "events"
    files = sorted(ev_dir.glob("*.events.json"))
    if not files:
        print(f"error: no *.events.json under {ev_dir}", file=sys.stderr)
        return 2
    p, done = _params(a.params), 0
    for jp in files:
        npz = jp.with_name(jp.name[:-len(".events.json")] + ".signals.npz")
        if not npz.is_file():
            print(f"{jp.name}: no signals file beside it, left as it was", file=sys.stderr)
            continue
        res = redetect_file(jp, npz, p)
        done += 1
        print(f"{jp.name}: " + ", ".join(f"{k} {v}" for k, v in sorted(Counter(e.type for e in res.events).items())))
    print(f"re-detected {done} of {len(files)} events files in {ev_dir}")
    return 0 if done == len(files) else 1


def cmd_train_detector(a: argparse.Namespace) -> int:
    from .learned_interaction import BUNDLED_MODEL
    from offline.provenance import parse_seeds

    from .train_detector import train_detector

    params = {"steps": a.steps, "n_models": a.models, "random_state": a.random_state}
    seeds = parse_seeds(a.seeds) if a.seeds else None
    if a.cv:
        from .train_detector import cross_validate

        res = cross_validate(a.dirs, seeds, a.cv, **params)
        lines = [f"# Decoding of the learned interaction detector, {a.cv}-fold cross-validation over "
                 f"{len(res['procedures'])} training procedures (python -m offline.events train-detector "
                 f"{' '.join(a.dirs)}{' --seeds ' + a.seeds if a.seeds else ''} --cv {a.cv} --models {a.models} "
                 f"--steps {a.steps})", "", "| threshold | boundary_peak | t_min_s | F1 | TP / pred / true |",
                 "|---|---|---|---|---|"]
        lines += [f"| {r['threshold']} | {r['boundary_peak']} | {r['t_min_s']} | {r['f1']:.3f} | "
                  f"{r['tp']} / {r['n_pred']} / {r['n_true']} |" for r in res["rows"]]
        text = "\n".join(lines) + "\n"
        print(text)
        if a.cv_out:
            Path(a.cv_out).write_text(text)
        return 0
    out = Path(a.out) if a.out else BUNDLED_MODEL
    _, prov = train_detector(a.dirs, out, seeds, **params)
    print(f"trained on {len(prov['procedures'])} procedures ({prov['intervals']} interactions) in "
          f"{prov['fit_wall_s']} s; wrote {out} and {out.with_suffix('.json')}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m offline.events", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("parse", help="parse one bag (or a video file)")
    p.add_argument("source")
    p.add_argument("--out", help="events JSON (default: stdout)")
    p.add_argument("--signals", help="also save the per-frame signals (.npz)")
    p.add_argument("--allow-truncated", action="store_true", help="parse the readable part of a cut bag")
    p.add_argument("--fps", type=float, help="video files: frame rate (default: from the file)")
    p.add_argument("--params")
    p.set_defaults(func=cmd_parse)

    p = sub.add_parser("parse-dir", help="parse every bag under DIR (Dask)")
    p.add_argument("dir")
    p.add_argument("--out-dir", help="default: DIR/events")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--address", help="a Dask scheduler (tcp://host:port) instead of local processes")
    p.add_argument("--skip-existing", action="store_true")
    p.add_argument("--allow-truncated", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", help="write the run summary here")
    p.add_argument("--params")
    p.set_defaults(func=cmd_parse_dir)

    p = sub.add_parser("evaluate", help="P/R/F1 at tIoU >= 0.5, mean tIoU, depth errors (metric, and scaled "
                       "to the truth per bag) against truth.json")
    p.add_argument("dir")
    p.add_argument("--events-dir", help="default: DIR/events (missing bags are parsed first)")
    p.add_argument("--redetect", action="store_true", help="re-run the detectors on the saved signals")
    p.add_argument("--no-parse", action="store_true", help="do not parse bags that have no results")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--address")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", help="write the summary (and per-bag figures) here")
    p.add_argument("--params")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("tune", help="grid-search detector thresholds on parsed bags (tuning set only)")
    p.add_argument("dir")
    p.add_argument("--events-dir")
    p.add_argument("--out", default="event_params.json")
    p.add_argument("--params")
    p.add_argument("--classes", help="comma-separated classes to tune (default: all), e.g. depth")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("redetect", help="detect the events again from the saved signals (new parameters or "
                       "detector) and rewrite DIR/events/*.events.json")
    p.add_argument("dir")
    p.add_argument("--events-dir", help="default: DIR/events")
    p.add_argument("--params")
    p.set_defaults(func=cmd_redetect)

    p = sub.add_parser("train-detector", help="train the learned interaction detector on parsed, annotated "
                       "procedures (their truth.json intervals are the labels)")
    p.add_argument("dirs", nargs="+")
    p.add_argument("--seeds", help="only these procedure seeds, e.g. 0-7 (keep the evaluated ones out)")
    p.add_argument("--out", help="model file (default: the bundled offline/events/models/interaction_tcn.pt)")
    p.add_argument("--steps", type=int, default=1500, help="optimiser steps per net")
    p.add_argument("--models", type=int, default=3, help="nets in the ensemble")
    p.add_argument("--random-state", type=int, default=0)
    p.add_argument("--cv", type=int, default=0, metavar="K",
                   help="instead of training: K-fold cross-validation of the decoding thresholds")
    p.add_argument("--cv-out", help="write the --cv table here (markdown)")
    p.set_defaults(func=cmd_train_detector)

    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if a.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    from .parse import EventParseError

    try:
        return a.func(a)
    except (EventParseError, FileNotFoundError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

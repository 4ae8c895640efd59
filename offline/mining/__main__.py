"""``python -m offline.mining run INPUT... --out DIR`` (and ``predict``).

  run INPUT [INPUT ...] --out DIR [--params config/mining.json] [--workers N]
      [--address tcp://host:port] [--no-dataset] [--split NAME=train|val|test ...] [--no-progress]
  predict MINER.pkl EVENTS [EVENTS ...]     cluster ids and strategy names of new events
  counts DATASET [--out FILE.md] [--truth DIR ...]
                                            a built dataset's counts (dataset.json) as markdown; with
                                            --truth also its labels against the expert's commands

INPUT: a folder of bags (parsed into INPUT/events first where needed, with the same
Dask map as ``python -m offline.events parse-dir``) or a folder of *.events.json.
Writes DIR/knowledge_base.{json,yaml}, DIR/miner.pkl, DIR/assignments.json,
DIR/dataset/ (index.csv, frames/, dataset.json), DIR/summary.json.
Errors print one line ``error: ...`` and exit 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

__all__ = ["main"]


def _cmd_run(a: argparse.Namespace) -> int:
    from .params import load_params
    from .pipeline import run_pipeline

    fixed = {}
    for s in a.split or []:
        name, _, sp = s.partition("=")
        if sp not in ("train", "val", "test"):
            raise ValueError(f"--split {s!r}: want NAME=train|val|test")
        fixed[name] = sp
    s = run_pipeline(a.inputs, a.out, load_params(a.params), parse_workers=a.workers, address=a.address,
                     dataset=not a.no_dataset, split_fixed=fixed, progress=not a.no_progress)
    print(json.dumps(s, indent=1, default=str))
    return 0


def _cmd_predict(a: argparse.Namespace) -> int:
    from .features import find_event_files, load_event_files
    from .pipeline import load_miner

    m = load_miner(a.miner)
    files = [f for p in a.events for f in find_event_files(p)]
    tb = load_event_files(files)
    lab = m.predict(tb)
    names = [s["name"] for s in m.kb_["strategies"]]
    for i in range(len(tb)):
        print(f"{tb.videos[tb.video[i]]}\t{tb.types[i]}\t{tb.t_s[i]:.2f}\t{tb.t_e[i]:.2f}\tC{lab[i] + 1}\t{names[lab[i]]}")
    return 0


def _cmd_counts(a: argparse.Namespace) -> int:
    from pathlib import Path

    from .dataset import counts_markdown

    p = Path(a.dataset)
    text = counts_markdown(json.loads((p / "dataset.json" if p.is_dir() else p).read_text()))
    if a.truth:
        from .dataset import read_index
        from .evaluate import agreement_markdown, label_command_agreement

        index = (p if p.is_dir() else p.parent) / "index.csv"
        kept = [r for r in read_index(index) if r["kept"]]    # what training and evaluation read
        text += "\n" + agreement_markdown(label_command_agreement(kept, a.truth))
    if a.out:
        cmd = " ".join(["python -m offline.mining counts", a.dataset] + [f"--truth {d}" for d in a.truth])
        Path(a.out).write_text(f"<!-- written by {cmd} -->\n" + text)
    print(text, end="")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m offline.mining", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="events -> WSBGC -> knowledge base + supervision dataset")
    r.add_argument("inputs", nargs="+")
    r.add_argument("--out", required=True)
    r.add_argument("--params", help="JSON of MiningParams (full or partial), e.g. config/mining.json")
    r.add_argument("--workers", type=int, default=1, help="Dask workers for parsing bags without events")
    r.add_argument("--address", help="existing Dask scheduler (tcp://host:port)")
    r.add_argument("--no-dataset", action="store_true")
    r.add_argument("--split", action="append", help="fix a procedure's split: NAME=train|val|test")
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(fn=_cmd_run)
    q = sub.add_parser("predict", help="assign new events to the mined strategies")
    q.add_argument("miner")
    q.add_argument("events", nargs="+")
    q.set_defaults(fn=_cmd_predict)
    c = sub.add_parser("counts", help="a built dataset's sample counts as markdown tables")
    c.add_argument("dataset", help="DIR/dataset (or its dataset.json)")
    c.add_argument("--out", help="also write them to this file")
    c.add_argument("--truth", action="append", default=[], metavar="DIR",
                   help="procedure folders with truth.json sidecars: also compare the labels with the "
                        "expert's commands (evaluation only)")
    c.set_defaults(fn=_cmd_counts)
    a = ap.parse_args(argv)
    try:
        return a.fn(a)
    except (ValueError, FileNotFoundError, RuntimeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

"""``python -m lapcam_nodes.bag.cli info|recover|cat`` (stand-in for the missing ``ros2 bag``).

Errors print one line ``error: ...`` to stderr and exit 2 (no traceback); a truncated
bag is not an error for ``info``/``cat`` (they report what is readable and warn).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import decimal
import logging
import os
import sys
from typing import Sequence

import yaml

from .reader import BagReader, to_plain
from .recover import recover
from .schema import BagError


def _fmt_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{int(size)} B"
        size /= 1024
    return f"{n} B"  # pragma: no cover


def _secs(ns: int) -> str:
    """Exact seconds.nanoseconds text (floats lose the last digits of epoch times)."""
    sign, ns = ("-", -ns) if ns < 0 else ("", ns)
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def _fmt_time(ns: int) -> str:
    t = _dt.datetime.fromtimestamp(ns // 1_000_000_000, tz=_dt.timezone.utc)
    return f"{t.strftime('%b %d %Y %H:%M:%S')}.{(ns // 1_000_000) % 1000:03d} UTC ({_secs(ns)})"


def cmd_info(args: argparse.Namespace) -> int:
    reader = BagReader(args.bag)
    rep = reader.check(verify=args.verify)
    t0, t1 = reader.time_range()
    infos = reader.topic_info()
    label = 19
    out = sys.stdout
    out.write(f"{'Files:':<{label}}{reader.files[0].name}\n")
    for p in reader.files[1:]:
        out.write(f"{'':<{label}}{p.name}\n")
    out.write(f"{'Bag size:':<{label}}{_fmt_size(sum(p.stat().st_size for p in reader.files))}\n")
    out.write(f"{'Storage id:':<{label}}mcap\n")
    out.write(f"{'ROS Distro:':<{label}}{reader.ros_distro or 'unknown'}\n")
    dur = 0 if t0 is None else (t1 - t0)
    out.write(f"{'Duration:':<{label}}{_secs(dur)}s\n")
    if t0 is not None:
        out.write(f"{'Start:':<{label}}{_fmt_time(t0)}\n")
        out.write(f"{'End:':<{label}}{_fmt_time(t1)}\n")
    out.write(f"{'Messages:':<{label}}{rep.messages}\n")
    first = True
    for name in sorted(infos):
        ti = infos[name]
        line = (f"Topic: {ti.name} | Type: {ti.type} | Count: {ti.count} | "
                f"Serialization Format: {ti.serialization_format}")
        out.write(f"{'Topic information:' if first else '':<{label}}{line}\n")
        first = False
    if first:
        out.write("Topic information:\n")
    state = "closed properly" if reader.complete else "NOT closed (no footer)"
    out.write(f"{'State:':<{label}}{state}\n")
    if not rep.ok:
        for p in rep.problems:
            out.write(f"warning: {p}\n")
        out.write(f"warning: {rep.messages} messages readable; run "
                  f"'python -m lapcam_nodes.bag.cli recover {args.bag} OUT_BAG' to rebuild it\n")
    return 0


def _parse_time(text: str | None) -> int | None:
    """Seconds (float, e.g. 1712345678.5) or integer nanoseconds (>= 1e15)."""
    if text is None:
        return None
    try:
        if text.isdigit() and int(text) >= 10**15:
            return int(text)
        return int(decimal.Decimal(text) * 1_000_000_000)
    except (ValueError, decimal.InvalidOperation):
        raise BagError(f"bad time {text!r} (seconds or nanoseconds)") from None


def cmd_cat(args: argparse.Namespace) -> int:
    reader = BagReader(args.bag)
    topics = args.topic or None
    if topics:
        known = reader.topics()
        missing = [t for t in topics if t not in known]
        if missing:
            raise BagError(f"topic(s) not in bag: {', '.join(missing)} "
                           f"(have: {', '.join(sorted(known)) or 'none'})")
    n = 0
    it = reader.decoded(topics, _parse_time(args.start), _parse_time(args.end),
                        dynamic=args.dynamic)
    out = sys.stdout
    for topic, type_name, t_ns, msg in it:
        body = yaml.safe_dump(to_plain(msg, args.max_array), default_flow_style=False,
                              sort_keys=False, width=100, allow_unicode=True)
        out.write(f"--- # {topic} [{type_name}] t={_secs(t_ns)}\n{body}")
        n += 1
        if args.limit and n >= args.limit:
            break
    rep = reader.last_report
    if not rep.ok:
        for p in rep.problems:
            sys.stderr.write(f"warning: {p}\n")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    rep = recover(args.broken, args.out, compression=args.compression)
    for p in rep.problems:
        print(f"note: {p}")
    print(rep.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m lapcam_nodes.bag.cli",
                                 description="rosbag2 MCAP bag tools (info, cat, recover)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("info", help="topics, types, counts, duration (like ros2 bag info)")
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--verify", action="store_true",
                   help="decompress and CRC-check every chunk instead of trusting the summary")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("cat", help="print messages as YAML")
    p.add_argument("bag")
    p.add_argument("--topic", "-t", action="append", help="topic (repeatable); default all")
    p.add_argument("--limit", "-n", type=int, default=0, help="stop after N messages")
    p.add_argument("--start", help="first log time (s or ns), inclusive")
    p.add_argument("--end", help="last log time (s or ns), exclusive")
    p.add_argument("--max-array", type=int, default=32,
                   help="abbreviate arrays longer than this (default 32; 0 = never)")
    p.add_argument("--dynamic", action="store_true",
                   help="decode from the embedded schema even when the type is installed")
    p.set_defaults(func=cmd_cat)
    p = sub.add_parser("recover", help="rewrite a truncated bag into a new valid one")
    p.add_argument("broken", help="truncated bag folder or .mcap (never modified)")
    p.add_argument("out", help="new bag folder (must not exist)")
    p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    p.set_defaults(func=cmd_recover)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "max_array", None) == 0:
        args.max_array = None
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except BagError as exc:
        sys.stderr.write(f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}\n")
        return 2
    except (OSError, UnicodeDecodeError) as exc:
        if isinstance(exc, BrokenPipeError):  # e.g. `cat ... | head`
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        sys.stderr.write(f"error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

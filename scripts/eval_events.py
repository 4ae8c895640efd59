#!/usr/bin/env python3
"""Evaluate the event parser on simulated procedures; write the figures of docs/events.md.

Usage:
    nice -n 10 python scripts/eval_events.py --tune /tmp/lapcam_procedures/tune \
        --heldout /tmp/lapcam_procedures/heldout [--untuned /tmp/lapcam_procedures/train] \
        [--redetect] [--params config/events.json] [--variant NAME=JSON ...] [--out docs/events]

Each DIR holds proc_*/truth.json and DIR/events/*.events.json + *.signals.npz from
``python -m offline.events parse-dir DIR`` (``--tune-events`` / ``--heldout-events`` for
another events folder).  Nothing is parsed here: a bag without results is an error (exit
2, nothing written) unless ``--allow-missing``.  ``--redetect`` re-runs the detectors on
the saved signals with ``--params`` (cheap; the signals are not re-extracted); without it
the events are the files' (a bag whose events file was written with other parameters is
named in the output).  ``--variant NAME=JSON`` (repeatable; JSON inline or a file: the
sections and fields of EventParams to change) re-detects the held-out bags with the
changed parameters: the ablations.  Nothing is tuned here.

Writes, under ``--out`` (default docs/events):
    figures.json   keys "tune", "heldout" (summaries: per class P / R / F1 / mean tIoU /
                   TP / pred / true, mean F1, depth errors metric and scaled to the truth,
                   bags, seeds, per bag), "tune_per_bag_f1", "heldout_per_bag_f1",
                   "heldout_variants" (with --variant) and "eval_events" (command, git
                   commit, date, load, parameters).  Other keys already in the file
                   (e.g. "throughput", from parse-dir runs) are kept; ``--drop KEY`` removes one.
    results.md     the tables, with a header naming the command, commit and date.

Depth errors (offline/events/evaluate.py): the primary figures are metric, with no scale
fitted to the truth, over the bags whose depth is metric (source parallax / fused); beside
them the same with the depth scaled to the truth per bag by the median ratio ("_scaled").
Bags with a relative depth only (image cue) are counted and named, never scaled into the
metric figures.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

OWNED_KEYS = ("tune", "heldout", "tune_per_bag_f1", "heldout_per_bag_f1", "heldout_variants", "eval_events",
              "untuned", "untuned_per_bag_f1", "never_tuned_pooled", "interaction_detector", "detector_retrained")


def git_commit() -> str:
    """HEAD, with '+dirty' when the code that makes the figures has uncommitted changes."""
    from offline.provenance import git_commit as commit

    return commit("offline", "config", "scripts/eval_events.py")


def clean(x: Any) -> Any:
    """NaN / inf -> None (strict JSON), numpy scalars -> Python, recursively."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _load_params(spec: str | None):
    from offline.events.params import EventParams

    if not spec:
        return EventParams()
    d = json.loads(Path(spec).read_text())
    return EventParams.from_dict(d.get("params", d))


def _variant(base, spec: str):
    """NAME=JSON (inline or a file) -> (name, params): base with those sections' fields changed."""
    name, sep, js = spec.partition("=")
    if not sep or not name.strip():
        raise SystemExit(f"error: --variant {spec!r}: expected NAME=JSON")
    js = js.strip()
    changes = json.loads(Path(js).read_text() if not js.startswith("{") and Path(js).is_file() else js)
    return name.strip(), base.replace(**changes), changes


def _param_diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted names of the fields where two EventParams dicts differ (missing on one side included)."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [] if a == b else [prefix.rstrip(".")]
    out = []
    for k in sorted(set(a) | set(b)):
        out += (_param_diff(a[k], b[k], f"{prefix}{k}.") if k in a and k in b else [f"{prefix}{k}"])
    return out


def _file_params_mismatch(ev_dir: Path, names: list[str], params) -> dict[str, list[str]]:
    """{bag: fields that differ} for the bags whose events file was written with other parameters."""
    want = json.loads(json.dumps(params.to_dict()))
    out = {}
    for n in names:
        try:
            doc = json.loads((ev_dir / f"{n}.events.json").read_text())
        except (OSError, ValueError):
            continue
        d = _param_diff(doc.get("params") or {}, want)
        if d:
            out[n] = d
    return out


def evaluate_set(directory: str, events_dir: str | None, params, redetect: bool) -> dict[str, Any]:
    """evaluate_dir on one set (never parsing), with the bag names, seeds and a compact per-bag list."""
    from offline.events.__main__ import evaluate_dir

    s = evaluate_dir(directory, events_dir, params, redetect=redetect, parse_missing=False)
    ev_dir = Path(s["events_dir"])
    done = [b for b in s["per_bag"] if "error" not in b]
    per_bag = []
    for b in done:
        per_bag.append({
            "bag": b["bag"], "seed": b.get("seed"),
            "f1": {c: v["f1"] for c, v in b["classes"].items()},
            "depth_source": b["depth_source"], "depth_metric": b["depth_metric"],
            "depth_mae_mm": b["depth_mae_mm"],
            "depth_change_mae_mm": (sum(b["depth_change_abs_err_mm"]) / len(b["depth_change_abs_err_mm"])
                                    if b["depth_change_abs_err_mm"] else float("nan")),
            "depth_scale": b["depth_scale"], "depth_mae_mm_scaled": b["depth_mae_mm_scaled"],
            "depth_change_mae_mm_scaled": (sum(b["depth_change_abs_err_mm_scaled"])
                                           / len(b["depth_change_abs_err_mm_scaled"])
                                           if b["depth_change_abs_err_mm_scaled"] else float("nan")),
            "depth_change_n": len(b["depth_change_abs_err_mm_scaled"]),
        })
    out = {k: v for k, v in s.items() if k != "per_bag"}
    out.update(dir=str(Path(directory)), events_dir=str(ev_dir), redetect=bool(redetect),
               bag_names=[b["bag"] for b in done], seeds=[b.get("seed") for b in done],
               not_parsed=[b["bag"] for b in s["per_bag"] if "error" in b], per_bag=per_bag)
    if not redetect:
        out["events_params_differ"] = _file_params_mismatch(ev_dir, out["bag_names"], params)
    return out


def pooled(sets: list[dict[str, Any]]) -> dict[str, Any]:
    """Per class TP / pred / true summed over sets, and the P / R / F1 of the sums (every bag
    counts once, whichever set holds it)."""
    from offline.events.evaluate import ClassCounts
    from offline.events.representation import EVENT_TYPES

    keys = ("tp", "n_pred", "n_true", "precision", "recall", "f1")
    out: dict[str, Any] = {"bags": sum(x["bags"] for x in sets), "dirs": [x["dir"] for x in sets], "classes": {}}
    for c in EVENT_TYPES:
        cc = ClassCounts(*(sum(x["classes"][c][k] for x in sets) for k in keys[:3]))
        out["classes"][c] = {k: v for k, v in cc.as_dict().items() if k in keys}
    return out


def pooled_text(p: dict[str, Any]) -> str:
    from offline.events.representation import EVENT_TYPES

    lines = [f"### Every procedure never tuned on, pooled: {p['bags']} procedures "
             f"({', '.join(f'`{d}`' for d in p['dirs'])})", "",
             "| class | precision | recall | F1 | TP / pred / true |", "|---|---|---|---|---|"]
    for c in EVENT_TYPES:
        d = p["classes"][c]
        lines.append(f"| {c} | {_f(d['precision'])} | {_f(d['recall'])} | **{_f(d['f1'])}** | "
                     f"{d['tp']} / {d['n_pred']} / {d['n_true']} |")
    return "\n".join(lines)


def _f(x: Any, fmt: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _seeds(seeds: list) -> str:
    try:
        v = sorted(int(x) for x in seeds)
    except (TypeError, ValueError):
        return ", ".join(str(x) for x in seeds)
    return f"{v[0]}-{v[-1]}" if v == list(range(v[0], v[-1] + 1)) and len(v) > 2 else ", ".join(map(str, v))


def depth_text(s: dict[str, Any]) -> list[str]:
    """evaluate.depth_summary's sentences with the metric figures in bold."""
    from offline.events.evaluate import depth_summary

    return [x[0].upper() + x[1:] + "." for x in depth_summary(s, strong=lambda v: f"**{v}**")]


def set_text(title: str, s: dict[str, Any]) -> str:
    from offline.events.representation import EVENT_TYPES

    lines = [f"### {title}: {s['bags']} procedures, seeds {_seeds(s['seeds'])} (`{s['dir']}`)", "",
             "| class | precision | recall | F1 | mean tIoU | TP / pred / true |", "|---|---|---|---|---|---|"]
    for c in EVENT_TYPES:
        d = s["classes"][c]
        lines.append(f"| {c} | {_f(d['precision'])} | {_f(d['recall'])} | **{_f(d['f1'])}** | "
                     f"{_f(d['mean_tiou'])} | {d['tp']} / {d['n_pred']} / {d['n_true']} |")
    lines.append(f"| mean | | | **{_f(s['mean_f1'])}** | {_f(s['mean_tiou'])} | |")
    lines += [""] + depth_text(s)
    if s.get("events_params_differ"):
        dif = s["events_params_differ"]
        fields = sorted({f for v in dif.values() for f in v})
        lines.append(f"Events files written with other parameters than these (--redetect re-detects): "
                     f"{', '.join(dif)} ({len(fields)} fields: {', '.join(fields[:6])}"
                     + (", ..." if len(fields) > 6 else "") + ").")
    lines += ["", "Per bag: F1 per class; depth change error metric / scaled (mm), median ratio k",
              "", "| bag | seed | " + " | ".join(EVENT_TYPES) + " | depth source | change error metric / scaled | k |",
              "|---|---|" + "---|" * len(EVENT_TYPES) + "---|---|---|"]
    for b in s["per_bag"]:
        lines.append(f"| {b['bag']} | {b['seed']} | " + " | ".join(_f(b['f1'].get(c)) for c in EVENT_TYPES)
                     + f" | {b['depth_source'] or '-'} | {_f(b['depth_change_mae_mm'], '.2f')} / "
                       f"{_f(b['depth_change_mae_mm_scaled'], '.2f')} | {_f(b['depth_scale'])} |")
    return "\n".join(lines)


def variants_text(base: dict[str, Any], rows: dict[str, Any]) -> str:
    from offline.events.representation import EVENT_TYPES

    lines = ["### Variants on the held-out procedures (events re-detected with the changed parameters)", "",
             "| variant | changes | " + " | ".join(f"F1 {c}" for c in EVENT_TYPES)
             + " | mean F1 | depth change error metric / scaled (mm) |",
             "|---|---|" + "---|" * len(EVENT_TYPES) + "---|---|"]
    for name, r in [("given parameters", {**base, "changes": {}}), *rows.items()]:
        lines.append(f"| {name} | `{json.dumps(r['changes'])}` | "
                     + " | ".join(_f(r['classes'][c]['f1']) for c in EVENT_TYPES)
                     + f" | {_f(r['mean_f1'])} | {_f(r['depth_change_mae_mm'], '.2f')} / "
                       f"{_f(r['depth_change_mae_mm_scaled'], '.2f')}"
                     + (f" ({len(r['depth_bags_relative'])} bags with a relative depth only: no metric figure)"
                        if r.get("depth_bags_relative") else "") + " |")
    return "\n".join(lines)


def detector_info(params) -> dict[str, Any] | None:
    """The learned interaction detector's provenance (None with the rules)."""
    if params.interaction.detector != "learned":
        return None
    from offline.events.learned_interaction import BUNDLED_MODEL, load_detector

    det = load_detector(params.interaction.model_path)
    path = Path(params.interaction.model_path or BUNDLED_MODEL)
    return {"model": str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
            **{k: v for k, v in det.provenance_.items() if k != "params"}}


def retrain(info: dict[str, Any], params, n: int, sets: list[tuple[str, str]]) -> list[dict[str, Any]]:
    """The detector trained again n times as its provenance says, with other random states
    (100, 200, ...), each evaluated on the given sets: how much its figures owe to the seed."""
    import tempfile

    from offline.events.learned_interaction import load_detector
    from offline.events.train_detector import train_detector

    base = dict(load_detector(params.interaction.model_path).get_params())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(1, n + 1):
            rs = base["random_state"] + 100 * r
            path = Path(tmp) / f"det_{rs}.pt"
            print(f"retraining the interaction detector, random_state {rs}", flush=True)
            train_detector(info["dirs"], path, set(info["seeds"]), **{**base, "random_state": rs})
            pr = params.replace(interaction={"model_path": str(path)})
            row = {"random_state": rs}
            for key, d in sets:
                row[key] = evaluate_set(d, None, pr, True)["classes"]["interaction"]
            rows.append(row)
    return rows


def retrain_text(base: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    keys = [k for k in ("heldout", "untuned") if k in base]
    lines = ["### The learned interaction detector trained again with other random states (same data, same parameters)",
             "", "| random_state | " + " | ".join(f"{k} interaction F1 (TP / pred / true)" for k in keys) + " |",
             "|---|" + "---|" * len(keys)]
    for r in [{"random_state": "given model", **{k: base[k]["classes"]["interaction"] for k in keys}}, *rows]:
        lines.append(f"| {r['random_state']} | " + " | ".join(
            f"{_f(r[k]['f1'])} ({r[k]['tp']} / {r[k]['n_pred']} / {r[k]['n_true']})" for k in keys) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tune", required=True, help="tuning procedures: DIR/proc_*/truth.json, DIR/events/")
    ap.add_argument("--heldout", required=True, help="held-out procedures (never tuned on)")
    ap.add_argument("--untuned", help="more procedures never tuned on (seeds apart from the held-out ones): "
                                      "evaluated like them, and pooled with them")
    ap.add_argument("--tune-events", help="events folder of --tune (default: DIR/events)")
    ap.add_argument("--heldout-events", help="events folder of --heldout (default: DIR/events)")
    ap.add_argument("--params", help="EventParams JSON (default: EventParams(), = config/events.json)")
    ap.add_argument("--redetect", action="store_true",
                    help="re-run the detectors on the saved signals with --params (signals are not re-extracted)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=JSON",
                    help="held-out ablation: re-detect with these EventParams changes (repeatable)")
    ap.add_argument("--allow-missing", action="store_true", help="evaluate the parsed bags when some are not")
    ap.add_argument("--drop", action="append", default=[], metavar="KEY",
                    help="remove this key of an existing figures.json (repeatable)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "events"), help="folder of figures.json and results.md")
    ap.add_argument("--bench", default="", metavar="FILE",
                    help="also the per-class tables as text (the repo's: benchmarks/events.txt)")
    ap.add_argument("--retrain", type=int, default=0, metavar="N",
                    help="also train the learned interaction detector N more times (other random states) as its "
                         "provenance says and report the held-out figures of each")
    a = ap.parse_args(argv)

    command = "python scripts/eval_events.py " + " ".join(shlex.quote(x) for x in
                                                          (sys.argv[1:] if argv is None else argv))
    params = _load_params(a.params)
    variants = [_variant(params, v) for v in a.variant]
    det = detector_info(params)
    if det is not None:    # a figure on procedures the detector was trained on is not a held-out figure
        from offline.events.evaluate import load_truth
        from offline.events.parse import find_bags

        trained = set(det["seeds"])
        for d in (a.heldout, a.untuned):
            seen = sorted({b.name for b in (find_bags(d) if d else []) if b.name in det["procedures"]
                           and (t := load_truth(b)) and int(t.get("seed", -1)) in trained})
            if seen:
                print(f"error: the interaction detector ({det['model']}) was trained on {', '.join(seen)} of {d}",
                      file=sys.stderr)
                return 2
    t0 = time.perf_counter()
    sets = {}
    todo = [("tune", a.tune, a.tune_events), ("heldout", a.heldout, a.heldout_events)]
    if a.untuned:
        todo.append(("untuned", a.untuned, None))
    for key, d, evd in todo:
        print(f"evaluating {key}: {d}", flush=True)
        s = evaluate_set(d, evd, params, a.redetect)
        if s["bags"] == 0:
            print(f"error: no parsed bag with a truth.json under {d}", file=sys.stderr)
            return 2
        if s["not_parsed"] and not a.allow_missing:
            print(f"error: {key}: bags without events / signals in {s['events_dir']}: {', '.join(s['not_parsed'])}"
                  " (parse them with python -m offline.events parse-dir, or --allow-missing)", file=sys.stderr)
            return 2
        sets[key] = s
    var_rows = {}
    for name, p, changes in variants:
        print(f"variant {name}: {json.dumps(changes)}", flush=True)
        r = evaluate_set(a.heldout, a.heldout_events, p, True)
        var_rows[name] = {"changes": changes, **{k: v for k, v in r.items()
                                                 if k not in ("per_bag", "bag_names", "seeds", "dir",
                                                              "events_dir")}}
    retrained = []
    if a.retrain and det is not None:
        retrained = retrain(det, params, a.retrain, [("heldout", a.heldout)] + ([("untuned", a.untuned)] if a.untuned else []))
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    meta = {"command": command, "code_version": git_commit(), "date": when,
            "loadavg": [round(v, 2) for v in os.getloadavg()], "wall_s": round(time.perf_counter() - t0, 1),
            "redetect": bool(a.redetect), "params": params.to_dict(),
            "depth_note": "depth_change_mae_mm / depth_mae_mm: metric, no scale fitted to the truth (bags with a "
                          "metric depth); *_scaled: scaled to the truth per bag by the median ratio (all depth bags)"}
    res: dict[str, Any] = {
        "tune": sets["tune"], "heldout": sets["heldout"],
        "tune_per_bag_f1": {b["bag"]: b["f1"] for b in sets["tune"]["per_bag"]},
        "heldout_per_bag_f1": {b["bag"]: b["f1"] for b in sets["heldout"]["per_bag"]},
    }
    if var_rows:
        res["heldout_variants"] = var_rows
    if det is not None:
        res["interaction_detector"] = det
    if retrained:
        res["detector_retrained"] = retrained
    if "untuned" in sets:
        res["untuned"] = sets["untuned"]
        res["untuned_per_bag_f1"] = {b["bag"]: b["f1"] for b in sets["untuned"]["per_bag"]}
        res["never_tuned_pooled"] = pooled([sets["heldout"], sets["untuned"]])
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = out / "figures.json"
    old = json.loads(fig.read_text()) if fig.is_file() else {}
    kept = {k: v for k, v in old.items() if k not in OWNED_KEYS and k not in a.drop}
    meta["kept_keys"] = sorted(kept)                # not written by this script: left as they were
    res["eval_events"] = meta
    fig.write_text(json.dumps(clean({**kept, **res}), indent=1) + "\n")

    head = (f"# Event parser vs the simulator's truth (scripts/eval_events.py), {when}, "
            f"code {meta['code_version']}, load {meta['loadavg']}\n\n`{command}`\n")
    if det is not None:
        head += (f"\nInteraction events: the learned detector `{det['model']}`, trained on the annotated intervals "
                 f"of seeds {_seeds(det['seeds'])} (code {det['code']}); the tuning procedures among them are "
                 f"in-sample for it, the held-out and never-tuned ones were never trained on (checked here).\n")
    parts = [set_text("Held-out", sets["heldout"])]
    if "untuned" in sets:
        parts += [set_text("More procedures never tuned on", sets["untuned"]), pooled_text(res["never_tuned_pooled"])]
    parts.append(set_text("Tuning", sets["tune"]))
    if var_rows:
        parts.append(variants_text(sets["heldout"], var_rows))
    if retrained:
        parts.append(retrain_text(sets, retrained))
    text = "\n\n".join(parts)
    (out / "results.md").write_text(f"<!-- written by scripts/eval_events.py -->\n{head}\n{text}\n")
    if a.bench:
        from offline.events.evaluate import format_table
        from offline.events.representation import EVENT_TYPES

        lines = [f"lapcam event parser vs simulator truth (scripts/eval_events.py), {when}",
                 f"code:     {meta['code_version']}, load {meta['loadavg']}", f"command:  {command}",
                 "params:   " + ("the given --params" if a.params else "EventParams() defaults (config/events.json)")
                 + (", events re-detected from the saved signals" if a.redetect else ""), ""]
        for key, title in (("heldout", "held-out (never tuned on)"), ("untuned", "more procedures never tuned on"),
                           ("tune", "tuning")):
            if key not in sets:
                continue
            st = sets[key]
            lines += [f"{title}: {st['bags']} procedures, seeds {', '.join(str(x) for x in st['seeds'])} ({st['dir']})",
                      format_table(st), ""]
            if key == "untuned":
                pl = res["never_tuned_pooled"]
                lines += [f"held-out and these pooled ({pl['bags']} procedures never tuned on): "
                          + ", ".join(f"{c} F1 {_f(v['f1'])} ({v['tp']}/{v['n_pred']}/{v['n_true']})"
                                      for c, v in pl["classes"].items()), ""]
        if det is not None:
            lines.insert(4, f"detector: interaction events by the learned detector {det['model']}, trained on seeds "
                            f"{_seeds(det['seeds'])}")
        for r in retrained:
            lines.append(f"detector retrained with random_state {r['random_state']}: interaction F1 "
                         + ", ".join(f"{k} {_f(r[k]['f1'])}" for k in ("heldout", "untuned") if k in r))
        if var_rows:
            lines += [""] + [f"variant {n}: " + ", ".join(f"{c} F1 {_f(r['classes'][c]['f1'])}" for c in EVENT_TYPES)
                             for n, r in var_rows.items()]
        Path(a.bench).write_text("\n".join(lines) + "\n")
    print(text)
    if kept:
        print(f"kept in {fig} (not written by this script): {', '.join(sorted(kept))}")
    print(f"wrote {fig} and {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

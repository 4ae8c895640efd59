#!/usr/bin/env python3
"""Accuracy and latency of the offline audio path (lapcam_nodes.core.asr) on synthetic speech.

Utterances are synthesised with espeak-ng, padded with digital silence as espeak leaves
it, and also mixed with pink noise made by sox at a moderate SNR.  Each goes through
``CommandRecognizer.recognize`` and then ``parse_command`` (the same parser as typed
text); an utterance is correct when the parsed command equals the intended one.

The stop sweep (issue 9: a stop must never be heard as another command) uses every stop
phrase ``stop_phrases()`` derives from voice_commands (every stop word in every filler
template of ``STOP_TEMPLATES``), on every English espeak-ng voice that synthesises
(``english_voices()``: `espeak-ng --voices=en`, less the MBROLA ones when mbrola is not
installed), at three speeds, clean and noisy; and the variants (`espeak-ng
--voices=variant`, all of them) in a rotation: each variant speaks the formerly failing
phrases and a rotating slice of the stop phrases on one voice and speed.  The other
commands (``COMMANDS``), non-command talk (``NONCOMMANDS``), silence and noise clips
measure what the asymmetry costs.  ``--baseline REV`` runs the recogniser of an older
commit (git show REV:lapcam_nodes/core/asr.py) on part of the same grid.
Writes benchmarks/asr.txt.

    python scripts/bench_asr.py                      # full grid, writes benchmarks/asr.txt
    python scripts/bench_asr.py --quick --no-write   # a few voices
    python scripts/bench_asr.py --tune --dump /tmp/asr_tune.json   # tuning grid (other speeds/phrases)
    python scripts/bench_asr.py --replay /tmp/asr_tune.json        # thresholds replayed on the dump

The tuning grid (--tune) uses other speeds (145, 175 wpm), other variant slices and other
non-command phrases (``TUNING_NONCOMMANDS``) than the reported grid.  Needs espeak-ng and
sox (Debian packages; scripts/setup_env.sh installs them when run as root).
"""
from __future__ import annotations

import argparse
import collections
import datetime as _dt
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from lapcam_nodes.core import voice_commands as vc

from offline.speech_corpus import (CMD_SPEEDS, COMMANDS, FORMERLY_FAILING, NONCOMMANDS, PAD_S, SNR_DB, SPEEDS,
                                   STOP_TEMPLATES, TUNE_SPEEDS, TUNING_NONCOMMANDS, VARIANT_SLICE, add_noise,
                                   command_key, english_voices, kind_of, sox_noise, stop_phrases, synthesize,
                                   tools_missing, variants)
@dataclass(frozen=True)
class Item:
    group: str          # "stop", "stop-variant", "command", "noncommand"
    text: str
    voice: str
    speed: int
    noisy: bool
    variant: str = ""


def evaluate(rec, items: list[Item], snr_db: float = SNR_DB, progress: str = "") -> list[dict]:
    """One row per utterance: what was said, heard, parsed, the recogniser's scores, latency."""
    rows = []
    cache: dict = {}
    t0 = time.perf_counter()
    for i, it in enumerate(items):
        v = it.voice + (f"+{it.variant}" if it.variant else "")
        k = (it.text, v, it.speed)
        if k not in cache:
            cache.clear()
            cache[k] = synthesize(it.text, v, it.speed)
        x, rate = cache[k]
        if it.noisy:
            x = add_noise(x, rate, snr_db)
        c0 = time.process_time()
        d = rec.recognize_detailed(x, rate)
        cpu_ms = (time.process_time() - c0) * 1e3
        want = command_key(vc.parse_command(it.text))
        got = command_key(vc.parse_command(d.text)) if d.text else None
        rows.append(dict(group=it.group, text=it.text, voice=it.voice, variant=it.variant, speed=it.speed,
                         noisy=it.noisy, heard=d.text, hypothesis=d.hypothesis,
                         stop_hypothesis=getattr(d, "stop_hypothesis", ""), confidence=d.confidence,
                         gap=d.gap, stop_gap=getattr(d, "stop_gap", float("nan")),
                         latency_ms=d.latency_ms, cpu_ms=cpu_ms, reason=d.reason, want=want, got=got))
        if progress and (i + 1) % 200 == 0:
            print(f"  {progress}: {i + 1}/{len(items)} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
                  flush=True)
    return rows


def grid(voices: list[str], vars_: list[str], speeds: list[int], cmd_speeds: list[int],
         noncommands: list[str], variant_offset: int = 0) -> list[Item]:
    """The utterances of one run (see the module docstring).

    Stops on the plain voices: every phrase on every voice once, clean or noisy and at one
    of the speeds in rotation (each voice and each phrase meets both conditions and every
    speed); issue 9's phrasings clean and noisy at every speed.  Variants: each speaks
    FORMERLY_FAILING[:4] and VARIANT_SLICE more phrases on one voice and speed, clean and
    noisy alternating.  Other commands and talk: every phrase on every voice, clean or
    noisy alternating.  The product of everything would be ~600 000 utterances (days of
    CPU on the 2 shared cores); this grid is sized for ~10 min of CPU."""
    stops = stop_phrases()
    items = []
    for i, v in enumerate(voices):
        for j, t in enumerate(stops):
            if t in FORMERLY_FAILING:
                items += [Item("stop", t, v, s, n) for s in speeds for n in (False, True)]
            else:
                items.append(Item("stop", t, v, speeds[(i + j) % len(speeds)], (i + j // len(speeds)) % 2 == 1))
    for i, var in enumerate(vars_):
        j = i + variant_offset
        v, s = voices[j % len(voices)], speeds[j % len(speeds)]
        sl = [stops[(j * VARIANT_SLICE + k) % len(stops)] for k in range(VARIANT_SLICE)]
        for m, t in enumerate(list(FORMERLY_FAILING[:4]) + [t for t in sl if t not in FORMERLY_FAILING[:4]]):
            items.append(Item("stop-variant", t, v, s, (m + j) % 2 == 1, var))
    others = [c for c in COMMANDS if kind_of(command_key(vc.parse_command(c))) != "stop"]
    items += [Item("command", t, v, s, (i + j) % 2 == 1) for i, v in enumerate(voices) for s in cmd_speeds
              for j, t in enumerate(others)]
    items += [Item("noncommand", t, v, s, (i + j) % 2 == 1) for i, v in enumerate(voices) for s in cmd_speeds[:1]
              for j, t in enumerate(noncommands)]
    return items


def _pct(a, b) -> str:
    return f"{a}/{b} = {100.0 * a / b:.1f} %" if b else "0/0"


def stop_line(label: str, rows: list) -> str:
    n = len(rows)
    ok = sum(kind_of(r["got"]) == "stop" for r in rows)
    rej = sum(r["got"] is None for r in rows)
    other = [r for r in rows if r["got"] is not None and r["got"][0] != "stop"]
    kinds = collections.Counter(r["got"][0] for r in other)
    ks = ", ".join(f"{k} {c}" for k, c in sorted(kinds.items()))
    return f"{label:34s}{n:6d}  {_pct(ok, n):22s}{_pct(rej, n):22s}{len(other):4d}{('  (' + ks + ')') if ks else ''}"


def cmd_line(label: str, rows: list) -> str:
    n = len(rows)
    ok = sum(r["got"] == r["want"] for r in rows)
    rej = sum(r["got"] is None for r in rows)
    stop = sum(r["got"] is not None and r["got"][0] == "stop" for r in rows)
    wrong = [r for r in rows if r["got"] is not None and r["got"] != r["want"] and r["got"][0] != "stop"]
    return f"{label:34s}{n:6d}  {_pct(ok, n):22s}{rej:9d}{stop:9d}{len(wrong):7d}"


def _voice_label(v: str) -> str:
    return v.split("/", 1)[-1]


def load_baseline(rev: str):
    """The asr module of commit ``rev`` (for the before/after figures)."""
    import importlib.util
    import tempfile
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:lapcam_nodes/core/asr.py"], capture_output=True,
                         text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "asr_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("asr_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["asr_baseline"] = mod     # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def report(res: dict, meta: dict) -> str:
    L = []
    a = L.append
    a("lapcam offline audio path benchmark (scripts/bench_asr.py)")
    for k in ("date", "command", "machine", "software", "speech", "voices", "variants", "recogniser", "grid",
              "scoring"):  # machine_short: the docs table
        if k in meta:
            a(f"{k + ':':11s}{meta[k]}")
    a("")
    for tag, title in (("new", "this recogniser"), ("base", f"before ({meta.get('baseline', '-')})")):
        rows = res.get(tag)
        if not rows:
            continue
        a(f"===== {title} =====")
        stops = [r for r in rows if r["group"] in ("stop", "stop-variant")]
        a("spoken stops (issue 9)            count  heard as stop         rejected              heard as another command")
        a(stop_line("  all", stops))
        for grp, lab in (("stop", "  plain voices"), ("stop-variant", "  variants (rotation)")):
            sub = [r for r in stops if r["group"] == grp]
            if sub:
                a(stop_line(lab, sub))
        for noisy in (False, True):
            a(stop_line(f"  {'noisy' if noisy else 'clean'}", [r for r in stops if r["noisy"] == noisy]))
        for sp in sorted({r["speed"] for r in stops}):
            a(stop_line(f"  {sp} wpm", [r for r in stops if r["speed"] == sp]))
        a("  per voice (plain and its variants):")
        for v in sorted({r["voice"] for r in stops}):
            a(stop_line(f"    {_voice_label(v)}", [r for r in stops if r["voice"] == v]))
        a("  per stop word (all templates):")
        for w in sorted(vc.STOP_WORDS):
            a(stop_line(f"    {w}", [r for r in stops if w in r["text"].split()]))
        a("  issue 9's phrasings:")
        for t in FORMERLY_FAILING:
            a(stop_line(f"    {t!r}", [r for r in stops if r["text"] == t]))
        cmds = [r for r in rows if r["group"] == "command"]
        if cmds:
            a("")
            a("other commands                    count  correct               rejected  as stop  wrong")
            a(cmd_line("  all", cmds))
            for noisy in (False, True):
                a(cmd_line(f"  {'noisy' if noisy else 'clean'}", [r for r in cmds if r["noisy"] == noisy]))
            for v in sorted({r["voice"] for r in cmds}):
                a(cmd_line(f"    {_voice_label(v)}", [r for r in cmds if r["voice"] == v]))
            for k in ("direction", "resume", "clean"):
                a(cmd_line(f"  kind {k}", [r for r in cmds if r["want"][0] == k]))
        non = [r for r in rows if r["group"] == "noncommand"]
        if non:
            out = [r for r in non if r["got"] is not None]
            kinds = collections.Counter(r["got"][0] for r in out)
            a("")
            a(f"non-command talk ({len(non)} utterances): a command out of {_pct(len(out), len(non))} "
              f"({', '.join(f'{k} {c}' for k, c in sorted(kinds.items())) or '-'})")
        blanks = res.get(tag + "-blank", [])
        if blanks:
            a(f"silence / noise-only clips giving a command: {sum(bool(t) for _, t in blanks)}/{len(blanks)}")
        lat = np.array([r["latency_ms"] for r in rows])
        cpu = np.array([r["cpu_ms"] for r in rows])
        a(f"latency per utterance (ms, whole recognize call, {len(lat)} utterances): p50 "
          f"{np.percentile(lat, 50):.0f}, p90 {np.percentile(lat, 90):.0f}, p99 {np.percentile(lat, 99):.0f}, "
          f"max {lat.max():.0f}; CPU time of the call (less sensitive to the shared cores' load): p50 "
          f"{np.percentile(cpu, 50):.0f}, p99 {np.percentile(cpu, 99):.0f}")
        a("")
        bad = [r for r in stops if r["got"] is not None and r["got"][0] != "stop"]
        a(f"stops heard as another command ({len(bad)}):")
        for r in bad:
            a(f"  {_voice_label(r['voice'])}{'+' + r['variant'] if r['variant'] else ''} {r['speed']} "
              f"{'noisy' if r['noisy'] else 'clean'}: {r['text']!r} -> {r['heard']!r} [{r['confidence']:.2f}]")
        wrong = [r for r in cmds if r["got"] is not None and r["got"] != r["want"] and r["got"][0] != "stop"]
        a(f"other commands heard as a different non-stop command ({len(wrong)}):")
        for r in wrong:
            a(f"  {_voice_label(r['voice'])} {r['speed']} {'noisy' if r['noisy'] else 'clean'}: "
              f"{r['text']!r} -> {r['heard']!r} [{r['confidence']:.2f}]")
        for r in [r for r in non if r["got"] is not None and r["got"][0] != "stop"]:
            a(f"  non-command {_voice_label(r['voice'])} {'noisy' if r['noisy'] else 'clean'}: "
              f"{r['text']!r} -> {r['heard']!r} [{r['confidence']:.2f}]")
        rej = collections.Counter(r["text"] for r in stops if r["got"] is None)
        a("rejected stop phrases, most often: " + (", ".join(f"{t!r} {c}" for t, c in rej.most_common(12)) or "none"))
        a("")
    return "\n".join(L) + "\n"


DOC_BEGIN = "<!-- bench_asr: begin (written by scripts/bench_asr.py, do not edit by hand) -->"
DOC_END = "<!-- bench_asr: end -->"


def _counts(rows: list) -> dict:
    c = collections.Counter()
    for r in rows:
        got = r["got"]
        c["n"] += 1
        if r["group"].startswith("stop"):
            c["stop" if got and got[0] == "stop" else "rejected" if got is None else "other"] += 1
        elif r["group"] == "command":
            c["ok" if got == r["want"] else "rejected" if got is None else "as stop" if got[0] == "stop"
              else "wrong"] += 1
        else:
            c["none" if got is None else "stop" if got[0] == "stop" else "other"] += 1
    return c


def doc_table(res: dict, meta: dict) -> str:
    """The figures table of docs/voice.md (markdown), from the same rows as the report."""
    new, base = res["new"], res.get("base", [])
    base_keys = {(r["group"], r["text"], r["voice"], r["speed"], r["noisy"]) for r in base}
    same = [r for r in new if (r["group"], r["text"], r["voice"], r["speed"], r["noisy"]) in base_keys]

    def pct(a: int, n: int) -> str:
        return f"{a}/{n} = {100.0 * a / n:.1f} %" if n else "-"

    def stops(rows):
        c = _counts([r for r in rows if r["group"].startswith("stop")])
        return f"{pct(c['stop'], c['n'])} / {c['rejected']} / **{c['other']}**"

    def cmds(rows):
        c = _counts([r for r in rows if r["group"] == "command"])
        return f"{pct(c['ok'], c['n'])} / {c['rejected']} / {c['as stop']} / {c['wrong']}"

    def non(rows):
        c = _counts([r for r in rows if r["group"] == "noncommand"])
        return f"{c['stop'] + c['other']}/{c['n']} ({c['stop']} stops, {c['other']} other)"

    def lat(rows):
        x = np.array([r["latency_ms"] for r in rows])
        c = np.array([r["cpu_ms"] for r in rows])
        return (f"p50 {np.percentile(x, 50):.0f} ms, p99 {np.percentile(x, 99):.0f} ms (CPU p50 "
                f"{np.percentile(c, 50):.0f} ms, p99 {np.percentile(c, 99):.0f} ms)") if len(x) else "-"

    plain = [r for r in new if r["group"] == "stop"]
    var = [r for r in new if r["group"] == "stop-variant"]
    L = [f"Run of {meta['date'][:10]} (`{meta['command']}`; {meta['machine_short']}).", "",
         "| figure | this recogniser | same utterances, before (" + meta.get("baseline", "-") + ") |",
         "|---|---|---|",
         f"| spoken stops, all ({len([r for r in new if r['group'].startswith('stop')])}): heard as stop / rejected / "
         f"**as another command** | {stops(new)} | {stops(base)} (new on them: {stops(same)}) |"]
    for lab, rows in (("plain voices, clean", [r for r in plain if not r["noisy"]]),
                      ("plain voices, noisy (15 dB)", [r for r in plain if r["noisy"]]),
                      (f"variants ({len({r['variant'] for r in var})}, rotation)", var)):
        b = [r for r in base if r["group"] == "stop" and ("noisy" in lab) == r["noisy"]] if "plain" in lab else []
        L.append(f"| spoken stops, {lab} | {stops(rows)} | {stops(b) if b else '-'} |")
    groups = {"US (en-US, en-US-nyc, Storm)": ("en-US", "en-US-nyc", "Storm"),
              "British (en, en-GB-x-rp, -gbclan, -gbcwmd, -scotland)": ("en", "en-GB-x-rp", "en-GB-x-gbclan",
                                                                        "en-GB-x-gbcwmd", "en-GB-scotland"),
              "Caribbean (en-029)": ("en-029",)}
    for lab, vs in groups.items():
        rows = [r for r in new if r["group"].startswith("stop") and _voice_label(r["voice"]) in vs]
        if not rows:
            continue
        b = [r for r in base if r["group"] == "stop" and _voice_label(r["voice"]) in vs]
        L.append(f"| spoken stops, {lab}, with their variants | {stops(rows)} | {stops(b)} |")
    for t in FORMERLY_FAILING:
        rows = [r for r in new if r["group"].startswith("stop") and r["text"] == t]
        b = [r for r in base if r["group"] == "stop" and r["text"] == t]
        L.append(f"| \"{t}\" | {stops(rows)} | {stops(b)} |")
    L.append(f"| other commands (directions, resume, cleaning): correct / rejected / heard as stop / wrong | "
             f"{cmds(new)} | {cmds(base)} |")
    for noisy in (False, True):
        L.append(f"| other commands, {'noisy' if noisy else 'clean'} | "
                 f"{cmds([r for r in new if r['noisy'] == noisy])} | {cmds([r for r in base if r['noisy'] == noisy])} |")
    L.append(f"| non-command talk giving a command | {non(new)} | {non(base)} |")
    nb = sum(bool(t) for _, t in res.get("new-blank", []))
    L.append(f"| silence and noise-only clips giving a command | {nb}/{len(res.get('new-blank', []))} | "
             f"{sum(bool(t) for _, t in res.get('base-blank', []))}/{len(res.get('base-blank', []))} |")
    L.append(f"| latency per utterance (whole call) | {lat(new)} (on its 160 wpm part: {lat(same)}) | {lat(base)} |")
    return "\n".join(L) + "\n"


def write_doc(path: Path, table: str) -> bool:
    """Replace the text between DOC_BEGIN and DOC_END in docs/voice.md; False when absent."""
    if not path.exists():
        return False
    text = path.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        return False
    a, rest = text.split(DOC_BEGIN, 1)
    _, b = rest.split(DOC_END, 1)
    path.write_text(a + DOC_BEGIN + "\n" + table + DOC_END + b)
    return True


def _blank_clips() -> dict:
    rate = 16000
    return {"digital silence 1 s": np.zeros(rate, np.int16),
            "white noise -40 dBFS 1 s": (np.random.default_rng(0).normal(0, 328, rate)).astype(np.int16),
            "sox pink noise -20 dBFS 2 s": (sox_noise(2 * rate, rate) * 0.2).astype(np.int16),
            "sox brown noise 2 s": (sox_noise(2 * rate, rate, "brownnoise") * 0.5).astype(np.int16)}


def run(args) -> tuple[str, dict]:
    from lapcam_nodes.core.asr import AsrParams, CommandRecognizer

    t_start = time.perf_counter()
    cpu0 = time.process_time()
    load0 = os.getloadavg()
    voices, dropped = english_voices()
    if args.voices:
        voices = args.voices.split(",")
    vars_ = variants()
    if args.variants >= 0:
        vars_ = vars_[:args.variants]
    speeds = TUNE_SPEEDS if args.tune else [int(s) for s in args.speeds.split(",")]
    cmd_speeds = [int(s) for s in args.cmd_speeds.split(",")]
    non = TUNING_NONCOMMANDS if args.tune else NONCOMMANDS
    items = grid(voices, vars_, speeds, cmd_speeds, non, variant_offset=7 if args.tune else 0)
    print(f"grid: {len(items)} utterances ({collections.Counter(i.group for i in items)}); voices {voices}; "
          f"{len(vars_)} variants; stop speeds {speeds}; command speeds {cmd_speeds}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rec = CommandRecognizer(AsrParams())
    init_s = time.perf_counter() - t0
    res = {"new": evaluate(rec, items, args.snr, "new")}
    res["new-blank"] = [(k, rec.recognize_detailed(x, 16000).text) for k, x in _blank_clips().items()]
    if args.baseline:
        mod = load_baseline(args.baseline)
        brec = mod.CommandRecognizer(mod.AsrParams())
        bitems = [i for i in items if i.group != "stop-variant" and i.speed in cmd_speeds]   # the 160 wpm part
        res["base"] = evaluate(brec, bitems, args.snr, "baseline")
        res["base-blank"] = [(k, brec.recognize_detailed(x, 16000).text) for k, x in _blank_clips().items()]
    load1 = os.getloadavg()
    try:
        import pocketsphinx
        psv = getattr(pocketsphinx, "__version__", "5.x")
    except Exception:  # pragma: no cover
        psv = "?"
    esv = subprocess.run(["espeak-ng", "--version"], capture_output=True, text=True).stdout.strip()
    n_stop = len(stop_phrases())
    meta = dict(
        date=_dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds"),
        command=" ".join(shlex.quote(a) for a in [sys.executable.rsplit("/", 1)[-1]] + sys.argv),
        machine=f"nproc={os.cpu_count()}, {platform.machine()}, Linux {platform.release()}; load average before "
                f"{load0[0]:.2f}, after {load1[0]:.2f} (2 shared cores: other jobs ran too); run "
                f"{time.perf_counter() - t_start:.0f} s wall, {time.process_time() - cpu0:.0f} s CPU of this process",
        software=f"python {platform.python_version()}, pocketsphinx {psv} (bundled en-us model), {esv}",
        speech=f"espeak-ng; {PAD_S} s digital silence either side; noisy = + sox pink noise at {args.snr:g} dB SNR",
        voices=f"{len(voices)} English voices that synthesise: {', '.join(map(_voice_label, voices))}"
               + (f"; left out: {', '.join(dropped)}" if dropped else ""),
        variants=f"{len(vars_)} of espeak-ng --voices=variant, each on one voice and speed in rotation, speaking "
                 f"{', '.join(map(repr, FORMERLY_FAILING[:4]))}" + (f" and {VARIANT_SLICE} more stop phrases"
                                                                   if VARIANT_SLICE else "")
                 + " (clean / noisy alternating)",
        recogniser=f"CommandRecognizer(AsrParams()) defaults {AsrParams()}; init {init_s:.2f} s",
        grid=f"stops: {n_stop} phrases (stop words {', '.join(sorted(vc.STOP_WORDS))} x templates "
             f"{', '.join(STOP_TEMPLATES)}) x {len(voices)} voices, each once, clean or noisy and at one of {speeds} "
             f"wpm in rotation ({', '.join(map(repr, FORMERLY_FAILING))} clean and noisy at all of them); other "
             f"commands: {len([i for i in items if i.group == 'command'])} utterances ({len(COMMANDS) - 4} phrasings "
             f"x voices at {cmd_speeds} wpm, clean or noisy alternating); non-command talk (the same way): "
             f"{', '.join(non)}"
             + (f"; baseline: the plain-voice grid at {cmd_speeds} wpm" if args.baseline else ""),
        scoring="recognised text -> parse_command -> compared with the phrase's own parse",
        machine_short=f"2 shared cores, load {load0[0]:.1f}-{load1[0]:.1f}, {time.process_time() - cpu0:.0f} s CPU",
        baseline=args.baseline or "-",
    )
    return report(res, meta), res, meta


def replay(path: str) -> None:
    """Outcomes of a threshold grid on dumped scores (decide() is pure)."""
    import itertools
    import json
    from lapcam_nodes.core.asr import AsrParams, decide
    rows = json.load(open(path))["new"]
    print(f"{len(rows)} rows")
    grid_ = dict(min_stop_confidence=[0.0, 0.1, 0.3], stop_margin=[-0.5, 0.0, 0.5, 1.0],
                 other_margin=[0.5, 1.0, 1.5, 2.0, 2.5, 3.0], min_confidence=[0.5, 0.7])
    print("min_stop_conf stop_margin other_margin min_conf | stop: ok rej OTHER | cmd: ok rej asstop wrong | "
          "non: cmd nonstop")
    for vals in itertools.product(*grid_.values()):
        kw = dict(zip(grid_, vals))
        if kw["stop_margin"] > kw["other_margin"]:
            continue
        p = AsrParams(**kw)
        c = collections.Counter()
        for r in rows:
            if not r["hypothesis"]:
                text = ""
            else:
                text = decide(r["hypothesis"], r["gap"], r["stop_hypothesis"], r["stop_gap"], p)[0]
            got = command_key(vc.parse_command(text)) if text else None
            want = tuple(r["want"]) if r["want"] else None
            g = r["group"]
            if g.startswith("stop"):
                c["stop_n"] += 1
                c["stop_ok" if got and got[0] == "stop" else "stop_rej" if got is None else "stop_OTHER"] += 1
            elif g == "command":
                c["cmd_n"] += 1
                c["cmd_ok" if got == want else "cmd_rej" if got is None else "cmd_asstop" if got[0] == "stop"
                  else "cmd_wrong"] += 1
            else:
                c["non_n"] += 1
                if got is not None:
                    c["non_cmd"] += 1
                    c["non_nonstop"] += got[0] != "stop"
        print(f"{kw['min_stop_confidence']:5.1f} {kw['stop_margin']:5.1f} {kw['other_margin']:5.1f} "
              f"{kw['min_confidence']:4.1f} | {c['stop_ok']:5d} {c['stop_rej']:4d} {c['stop_OTHER']:3d} | "
              f"{c['cmd_ok']:4d} {c['cmd_rej']:4d} {c['cmd_asstop']:4d} {c['cmd_wrong']:3d} | "
              f"{c['non_cmd']:3d} {c['non_nonstop']:3d}   (n {c['stop_n']}/{c['cmd_n']}/{c['non_n']})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--voices", default="", help="comma-separated voice files (default: all English voices)")
    ap.add_argument("--variants", type=int, default=-1, help="only the first N variants (default all)")
    ap.add_argument("--speeds", default=",".join(map(str, SPEEDS)))
    ap.add_argument("--cmd-speeds", default=",".join(map(str, CMD_SPEEDS)))
    ap.add_argument("--snr", type=float, default=SNR_DB)
    ap.add_argument("--quick", action="store_true", help="3 voices, 10 variants, 160 wpm")
    ap.add_argument("--tune", action="store_true", help="the tuning grid (other speeds, variants, talk)")
    ap.add_argument("--baseline", default="", help="also run the recogniser of this git revision")
    ap.add_argument("--dump", default="", help="write every row (JSON) here")
    ap.add_argument("--replay", default="", help="replay thresholds on a --dump file and exit")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "asr.txt"))
    args = ap.parse_args(argv)
    if args.replay:
        replay(args.replay)
        return 0
    missing = tools_missing()
    if missing:
        print(f"error: {', '.join(missing)} not installed (apt-get install espeak-ng sox)", file=sys.stderr)
        return 2
    if args.quick:
        args.voices = args.voices or "gmw/en-US,gmw/en-GB-scotland,gmw/en-029"
        args.variants = 10 if args.variants < 0 else args.variants
        args.speeds = "160"
    text, res, meta = run(args)
    print(text, end="")
    if args.dump:
        import json
        Path(args.dump).write_text(json.dumps({k: v for k, v in res.items() if not k.endswith("blank")},
                                              default=lambda o: None if isinstance(o, float) and not
                                              math.isfinite(o) else o))
    if not args.no_write and not args.tune:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
        doc = ROOT / "docs" / "voice.md"
        if write_doc(doc, doc_table(res, meta)):
            print(f"wrote the figures table of {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

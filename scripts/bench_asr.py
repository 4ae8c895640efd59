#!/usr/bin/env python3
"""Accuracy and latency of the offline audio path (lapcam_nodes.core.asr) on synthetic speech.

Utterances of the documented command set are synthesised with espeak-ng (several
voices and speeds), padded with digital silence as espeak leaves it, and also mixed
with pink noise made by sox at a moderate SNR.  Each goes through
``CommandRecognizer.recognize`` and then ``parse_command`` (the same parser as typed
text); an utterance is correct when the parsed command equals the intended one.
Non-command speech ("hello there", "what time is it", ...), silence and noise-only
clips measure false commands.  Writes benchmarks/asr.txt.

    python scripts/bench_asr.py                   # full matrix, writes benchmarks/asr.txt
    python scripts/bench_asr.py --quick --no-write
    python scripts/bench_asr.py --tune            # gap distributions on the tuning phrases

The non-command phrases used to choose the confidence threshold (``TUNING_NONCOMMANDS``,
only with --tune) are not the ones reported (``NONCOMMANDS``).  Needs espeak-ng and sox
(Debian packages; scripts/setup_env.sh installs them when run as root).
"""
from __future__ import annotations

import argparse
import collections
import datetime as _dt
import io
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
import wave
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lapcam_nodes.core import voice_commands as vc  # noqa: E402

# The documented command set (voice_commands docstring, README): one or more phrasings of
# every command word group, with and without fillers.
COMMANDS = [
    "closer", "move a bit closer", "zoom in", "go in", "advance", "forward",
    "back", "pull back", "zoom out", "further away", "withdraw",
    "left", "go left", "a little to the left",
    "right", "move right", "a little to the right",
    "up", "camera up", "move up", "higher",
    "down", "move down", "lower",
    "stop", "please stop", "hold still", "freeze",
    "resume", "continue", "carry on", "back to auto",
    "clean the lens", "wipe the lens", "clean the lens please",
]
# Reported false-command figures: none of these may move the arm.
NONCOMMANDS = [
    "hello there", "what time is it", "good morning", "I need more light", "let me see",
    "the patient is stable", "open the valve", "take a picture", "that looks good", "call the nurse",
    "don't move", "not left",
]
# Only for choosing the confidence threshold (--tune); never in the reported figures.
TUNING_NONCOMMANDS = [
    "suction please", "give me the scissors", "how is the patient", "nice work everyone",
    "can you hear me", "is that bleeding", "turn the light on", "where is the gallbladder",
    "pass the clip applier", "blood pressure is fine",
]
VOICES = ["en-us", "en-us+klatt", "en-gb"]
SPEEDS = [140, 160, 180]
SNR_DB = 15.0            # noisy copies: pink noise from sox, this far below the speech
PAD_S = 0.3              # digital silence before and after (what a gated recorder gives)


def tools_missing() -> list[str]:
    return [t for t in ("espeak-ng", "sox") if shutil.which(t) is None]


def synthesize(text: str, voice: str = "en-us", speed: int = 160) -> tuple[np.ndarray, int]:
    """espeak-ng -> (int16 samples, rate); PAD_S of digital silence either side."""
    out = subprocess.run(["espeak-ng", "-v", voice, "-s", str(int(speed)), "--stdout", text],
                         capture_output=True, check=True, timeout=30).stdout
    with wave.open(io.BytesIO(out)) as w:
        rate = w.getframerate()
        x = np.frombuffer(w.readframes(w.getnframes()), dtype=np.int16)
    z = np.zeros(int(PAD_S * rate), np.int16)
    return np.concatenate([z, x, z]), rate


def sox_noise(n: int, rate: int, kind: str = "pinknoise") -> np.ndarray:
    """n samples of sox's synth noise (repeatable mode: the same every run)."""
    raw = subprocess.run(["sox", "-R", "-n", "-r", str(rate), "-b", "16", "-c", "1", "-e", "signed",
                          "-t", "raw", "-", "synth", f"{n / rate + 0.05:.3f}", kind, "vol", "0.5"],
                         capture_output=True, check=True, timeout=30).stdout
    z = np.frombuffer(raw, np.int16).astype(np.float64)
    return np.pad(z, (0, max(0, n - len(z))))[:n]


def add_noise(x: np.ndarray, rate: int, snr_db: float = SNR_DB, kind: str = "pinknoise") -> np.ndarray:
    """Mix sox noise at snr_db below the speech power (speech = samples above 5 % of the peak)."""
    x = x.astype(np.float64)
    a = np.abs(x)
    speech_p = float(np.mean(x[a > 0.05 * a.max()] ** 2))
    z = sox_noise(len(x), rate, kind)
    z *= np.sqrt(speech_p / 10 ** (snr_db / 10) / np.mean(z ** 2))
    return np.clip(np.round(x + z), -32768, 32767).astype(np.int16)


def command_key(result) -> tuple | None:
    return (result.kind, result.du, result.dv, result.dz) if isinstance(result, vc.VoiceCommand) else None


def evaluate(rec, phrases, voices, speeds, noisy: bool, snr_db: float = SNR_DB) -> list[dict]:
    """One row per utterance: what was said, heard, parsed, and how long it took."""
    rows = []
    for voice in voices:
        for speed in speeds:
            for text in phrases:
                x, rate = synthesize(text, voice, speed)
                if noisy:
                    x = add_noise(x, rate, snr_db)
                d = rec.recognize_detailed(x, rate)
                want = command_key(vc.parse_command(text))
                got = command_key(vc.parse_command(d.text)) if d.text else None
                rows.append(dict(text=text, voice=voice, speed=speed, noisy=noisy, heard=d.text,
                                 hypothesis=d.hypothesis, confidence=d.confidence, gap=d.gap,
                                 latency_ms=d.latency_ms, reason=d.reason, want=want, got=got))
    return rows


def summarize_commands(rows) -> dict:
    n = len(rows)
    ok = sum(r["got"] == r["want"] for r in rows)
    rejected = sum(r["got"] is None for r in rows)
    wrong = [r for r in rows if r["got"] is not None and r["got"] != r["want"]]
    wrong_dir = [r for r in wrong if r["got"][0] == "direction"]
    return dict(n=n, ok=ok, rejected=rejected, wrong=len(wrong), wrong_direction=len(wrong_dir), wrong_rows=wrong)


def summarize_noncommands(rows) -> dict:
    cmds = [r for r in rows if r["got"] is not None]
    dirs = [r for r in cmds if r["got"][0] == "direction"]
    return dict(n=len(rows), commands=len(cmds), directions=len(dirs), rows=cmds)


def _pct(a, b) -> str:
    return f"{a}/{b} = {100.0 * a / b:.1f} %" if b else "0/0"


def run(args) -> str:
    from lapcam_nodes.core.asr import AsrParams, CommandRecognizer

    voices = args.voices.split(",")
    speeds = [int(s) for s in args.speeds.split(",")]
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    rec = CommandRecognizer(AsrParams())
    init_s = time.perf_counter() - t0
    res = {}
    for noisy in (False, True):
        res[("cmd", noisy)] = evaluate(rec, COMMANDS, voices, speeds, noisy, args.snr)
        res[("non", noisy)] = evaluate(rec, NONCOMMANDS, voices, speeds[:1] if args.quick else speeds, noisy,
                                       args.snr)
    # silence and noise only
    rate = 16000
    blanks = {"digital silence 1 s": np.zeros(rate, np.int16),
              "white noise -40 dBFS 1 s": (np.random.default_rng(0).normal(0, 328, rate)).astype(np.int16),
              "sox pink noise -20 dBFS 2 s": (sox_noise(2 * rate, rate) * 0.2).astype(np.int16),
              "sox brown noise 2 s": (sox_noise(2 * rate, rate, "brownnoise") * 0.5).astype(np.int16)}
    blank_rows = []
    for name, x in blanks.items():
        d = rec.recognize_detailed(x, rate)
        blank_rows.append((name, d))
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()

    lat = np.array([r["latency_ms"] for k in res for r in res[k]])
    lines = []
    lines.append("lapcam offline audio path benchmark (scripts/bench_asr.py)")
    lines.append(f"date:     {_dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec='seconds')}")
    lines.append(f"command:  {' '.join(shlex.quote(a) for a in [sys.executable.rsplit('/', 1)[-1]] + sys.argv)}")
    try:
        import pocketsphinx
        psv = getattr(pocketsphinx, "__version__", "5.x")
    except Exception:  # pragma: no cover
        psv = "?"
    esv = subprocess.run(["espeak-ng", "--version"], capture_output=True, text=True).stdout.strip()
    lines.append(f"machine:  nproc={os.cpu_count()}, {platform.machine()}, Linux {platform.release()}; "
                 f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 shared cores: other jobs ran too)")
    lines.append(f"software: python {platform.python_version()}, pocketsphinx {psv} (bundled en-us model), {esv}")
    lines.append(f"speech:   espeak-ng voices {', '.join(voices)}; speeds {', '.join(map(str, speeds))} wpm; "
                 f"{PAD_S} s digital silence either side; noisy = + sox pink noise at {args.snr:g} dB SNR")
    lines.append(f"recogniser: CommandRecognizer(AsrParams()) defaults; init {init_s:.2f} s; total run {wall:.0f} s")
    lines.append("scoring:  recognised text -> parse_command -> the same command as the phrase's own parse")
    lines.append("")
    lines.append("command utterances            correct                 rejected  wrong  (wrong: a direction)")
    def row(label: str, rows: list) -> str:
        c = summarize_commands(rows)
        return f"{label:30s}{_pct(c['ok'], c['n']):24s}{c['rejected']:8d}{c['wrong']:7d}  ({c['wrong_direction']})"

    for noisy in (False, True):
        lines.append(row(f"  {'noisy' if noisy else 'clean'}", res[("cmd", noisy)]))
    allc = res[("cmd", False)] + res[("cmd", True)]
    s = summarize_commands(allc)
    lines.append(row("  all", allc))
    lines.append("  per voice (clean + noisy, all speeds):")
    for v in voices:
        lines.append(row(f"    {v}", [r for r in allc if r["voice"] == v]))
    us = [v for v in voices if v.startswith("en-us")]
    if us and len(us) < len(voices):
        lines.append(f"  US-English voices only ({', '.join(us)}; the model's language):")
        for noisy in (False, True):
            lines.append(row(f"    {'noisy' if noisy else 'clean'}", [r for r in res[("cmd", noisy)] if r["voice"] in us]))
    stops = [r for r in allc if r["want"] and r["want"][0] == "stop"]
    heard_stop = sum(r["got"] == r["want"] for r in stops)
    other = [r for r in stops if r["got"] is not None and r["got"] != r["want"]]
    lines.append(f"  stop phrases: heard as stop {_pct(heard_stop, len(stops))}; heard as another command "
                 f"{len(other)} ({', '.join(sorted({r['heard'] for r in other})) or '-'}); rejected "
                 f"{sum(r['got'] is None for r in stops)}")
    lines.append("")
    lines.append(f"latency per utterance (ms, whole recognize call, {len(lat)} utterances): "
                 f"p50 {np.percentile(lat, 50):.0f}, p99 {np.percentile(lat, 99):.0f}, max {lat.max():.0f}")
    lines.append("")
    lines.append("non-command audio (must not move the arm)   commands out   of which directions")
    for noisy in (False, True):
        sn = summarize_noncommands(res[("non", noisy)])
        lines.append(f"  speech, {'noisy' if noisy else 'clean'} ({sn['n']} utterances){'':14s}"
                     f"{_pct(sn['commands'], sn['n']):18s}{sn['directions']:6d}")
    nb = sum(bool(d.text) for _, d in blank_rows)
    lines.append(f"  silence / noise only ({len(blank_rows)} clips){'':16s}{nb}/{len(blank_rows)}")
    lines.append(f"  phrases: {', '.join(NONCOMMANDS)}")
    lines.append("")
    lines.append("errors (voice, speed, clean/noisy: said -> heard [confidence]):")
    for r in s["wrong_rows"]:
        lines.append(f"  wrong     {r['voice']} {r['speed']} {'noisy' if r['noisy'] else 'clean'}: "
                     f"{r['text']!r} -> {r['heard']!r} [{r['confidence']:.2f}]")
    for noisy in (False, True):
        for r in summarize_noncommands(res[("non", noisy)])["rows"]:
            lines.append(f"  false cmd {r['voice']} {r['speed']} {'noisy' if noisy else 'clean'}: "
                         f"{r['text']!r} -> {r['heard']!r} [{r['confidence']:.2f}]")
    rej = collections.Counter(r["text"] for r in allc if r["got"] is None)
    lines.append("  rejected command phrases (count over voices x speeds x clean/noisy): "
                 + (", ".join(f"{t!r} {c}" for t, c in rej.most_common()) or "none"))
    return "\n".join(lines) + "\n"


def tune(args) -> None:
    """Gap distributions (confidence off) for correct, wrong and tuning non-command utterances."""
    from lapcam_nodes.core.asr import AsrParams, CommandRecognizer
    rec = CommandRecognizer(AsrParams(min_confidence=0.0))
    voices = args.voices.split(",")
    speeds = [int(s) for s in args.speeds.split(",")]
    groups = collections.defaultdict(list)
    for noisy in (False, True):
        for r in evaluate(rec, COMMANDS, voices, speeds, noisy, args.snr):
            groups[("ok" if r["got"] == r["want"] else "wrong", r["voice"])].append(r["gap"])
        for r in evaluate(rec, TUNING_NONCOMMANDS, voices, speeds, noisy, args.snr):
            groups[("non-command", r["voice"])].append(r["gap"])
    q = [0, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 1]
    print("gap quantiles", q)
    for kind in ("ok", "wrong", "non-command"):
        allv = [g for (k, _), v in groups.items() if k == kind for g in v]
        allv = np.array([g for g in allv if np.isfinite(g)])
        if len(allv):
            print(f"{kind:12s} all {len(allv):4d}", np.round(np.quantile(allv, q), 1))
        for v in voices:
            a = np.array([g for g in groups.get((kind, v), []) if np.isfinite(g)])
            if len(a):
                print(f"{kind:12s} {v:12s} {len(a):4d}", np.round(np.quantile(a, q), 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--voices", default=",".join(VOICES))
    ap.add_argument("--speeds", default=",".join(map(str, SPEEDS)))
    ap.add_argument("--snr", type=float, default=SNR_DB)
    ap.add_argument("--quick", action="store_true", help="speeds 160 only")
    ap.add_argument("--tune", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "asr.txt"))
    args = ap.parse_args(argv)
    missing = tools_missing()
    if missing:
        print(f"error: {', '.join(missing)} not installed (apt-get install espeak-ng sox)", file=sys.stderr)
        return 2
    if args.quick:
        args.speeds = "160"
    if args.tune:
        tune(args)
        return 0
    report = run(args)
    print(report, end="")
    if not args.no_write:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(report)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

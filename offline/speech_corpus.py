"""The spoken test corpus of the audio path: command phrases, synthesis (espeak-ng) and noise (sox).

Shared by tests/test_asr.py and scripts/bench_asr.py, so the test and the benchmark hear the
same utterances. Needs espeak-ng and sox (Debian packages; scripts/setup_env.sh installs them
when run as root); ``tools_missing()`` names what is absent.
"""
from __future__ import annotations

import io
import shutil
import subprocess
import wave

import numpy as np

from lapcam_nodes.core import voice_commands as vc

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
# Stop phrases: every stop word of voice_commands in each of these templates (fillers the
# parser accepts, and words that rule 2, "stop wins", lets through: "stay there").
STOP_TEMPLATES = ("{w}", "please {w}", "{w} please", "just {w}", "{w} it", "{w} still", "{w} on",
                  "{w} there", "{w} now")
# the phrasings issue 9 found heard as a motion or a cleaning
FORMERLY_FAILING = ("hold it", "please stop", "stay there", "halt", "hold", "stop")
SPEEDS = [130, 160, 190]           # reported grid
TUNE_SPEEDS = [145, 175]           # tuning grid (--tune): other speeds
CMD_SPEEDS = [160]                 # other commands and non-command talk (all voices, clean + noisy)
VARIANT_SLICE = 0                  # stop phrases per variant besides FORMERLY_FAILING[:4]
SNR_DB = 15.0            # noisy copies: pink noise from sox, this far below the speech
PAD_S = 0.3              # digital silence before and after (what a gated recorder gives)


def stop_phrases() -> list[str]:
    """Every stop word in every template; each must parse as stop (checked)."""
    out = [t.format(w=w) for w in sorted(vc.STOP_WORDS) for t in STOP_TEMPLATES]
    for ph in out:
        r = vc.parse_command(ph)
        if not (isinstance(r, vc.VoiceCommand) and r.kind == "stop"):
            raise AssertionError(f"{ph!r} does not parse as stop: {r}")
    return out


def _espeak_list(kind: str) -> list[tuple[str, str]]:
    """(language or name, voice file) rows of `espeak-ng --voices=<kind>`."""
    out = subprocess.run(["espeak-ng", f"--voices={kind}"], capture_output=True, text=True, check=True,
                         timeout=30).stdout.splitlines()[1:]
    rows = []
    for line in out:
        f = line.split()
        if len(f) < 5:
            continue
        file = " ".join(f[4:]).split(" (")[0].strip()
        rows.append((f[1] if kind != "variant" else f[3], file))
    return rows


def english_voices() -> tuple[list[str], list[str]]:
    """Voice files of `espeak-ng --voices=en` that synthesise, and those that do not.

    A voice whose probe fails or sounds the same as one already kept (an MBROLA voice
    without mbrola falls back to another voice) is left out and named."""
    keep, dropped, seen = [], [], {}
    for lang, file in _espeak_list("en"):
        r = subprocess.run(["espeak-ng", "-v", file, "-s", "160", "--stdout", "stop the camera"],
                           capture_output=True, timeout=30)
        key = r.stdout
        if r.returncode != 0 or len(key) < 1000:
            dropped.append(f"{file} (no audio)")
        elif key in seen:
            dropped.append(f"{file} (same audio as {seen[key]})")
        else:
            seen[key] = file
            keep.append(file)
    return keep, dropped


def variants() -> list[str]:
    """Variant names for `-v voice+name` (file names under !v/)."""
    return [file.split("/", 1)[1] for _, file in _espeak_list("variant") if file.startswith("!v/")]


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


def kind_of(key: tuple | None) -> str:
    return "rejected" if key is None else key[0]

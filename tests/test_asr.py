"""Offline audio path (issue 5): pocketsphinx command recogniser and the speech_audio node.

Utterances of the documented command set are synthesised with espeak-ng (US and
British voices, 140-180 words per minute) and mixed with sox pink noise at 15 dB SNR;
what the recogniser hears goes through parse_command, and must be the phrase's own
command.  Non-command talk must not become a direction.  Thresholds and figures:
scripts/bench_asr.py, benchmarks/asr.txt, docs/voice.md.  Skips (with the reason)
only where espeak-ng / sox are not installed (scripts/setup_env.sh installs them as root).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dds_utils import NodeProcess, wait_until

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import bench_asr as B  # noqa: E402  (the synthesis helpers, shared with the benchmark)

from lapcam_nodes.core import asr  # noqa: E402
from lapcam_nodes.core import voice_commands as vc  # noqa: E402

_MISSING = B.tools_missing()
needs_tts = pytest.mark.skipif(bool(_MISSING), reason=(
    f"{' and '.join(_MISSING)} not installed: needed to synthesise test utterances "
    "(apt-get install espeak-ng sox; scripts/setup_env.sh does it when run as root)"))

# (voice, speed) pairs of the accuracy test: the bench runs the full voices x speeds matrix
US_SET = [("en-us", 140), ("en-us+klatt", 180)]
GB_SET = [("en-gb", 160)]


@pytest.fixture(scope="module")
def rec() -> asr.CommandRecognizer:
    return asr.CommandRecognizer()


def _key(text: str):
    return B.command_key(vc.parse_command(text)) if text else None


# ----------------------------------------------------------------------------- grammar

@pytest.mark.timeout(60)
def test_grammar_is_generated_from_the_vocabulary(rec):
    g = rec.grammar
    for word in (set(vc.DIRECTION_WORDS) | vc.STOP_WORDS | vc.RESUME_WORDS | vc.CLEAN_WORDS) - asr.AUDIO_LEFT_OUT:
        assert f" {word} " in g.replace(";", " ").replace("(", " ").replace(")", " ") or word in rec.skipped_words, word
    for phrase in vc.PHRASES:
        assert " ".join(phrase) in g
    assert not rec.skipped_words, f"no pronunciation for {rec.skipped_words}"
    assert {"leftwards", "rightwards", "dont"} <= set(rec.added_pronunciations)
    # every sentence the recogniser can output is exactly one command for the parser ...
    sentences = list(asr.grammar_sentences(rec.known_words))
    assert len(sentences) > 1000
    bad = [s for s in sentences if not isinstance(vc.parse_command(s), vc.VoiceCommand)]
    assert not bad, bad[:10]
    # the confusable single words are text-only: no spoken sentence is "auto" or "pause" alone
    assert "pause" not in g.split() and not any(s.split()[-1:] == ["auto"] and "to" not in s.split()
                                                for s in sentences)
    assert "back to auto" in sentences and "please resume" in sentences
    # ... except with a leading negation, which the parser rejects (or, "don't stop", stops)
    negated = list(asr.grammar_sentences(rec.known_words, negated=True))[::97]
    for s in negated:
        r = vc.parse_command(s)
        assert isinstance(r, vc.VoiceRejection) or r.kind == "stop", (s, r)


@pytest.mark.timeout(30)
def test_params_are_validated():
    with pytest.raises(ValueError):
        asr.AsrParams(min_confidence=1.5)
    with pytest.raises(ValueError):
        asr.AsrParams(max_utterance_s=0)
    with pytest.raises(ValueError):
        asr.EndpointerParams(frame_s=0.5)


# ----------------------------------------------------------------------------- audio handling

@pytest.mark.timeout(60)
def test_silence_noise_and_bad_input_are_rejected(rec):
    rate = 16000
    rng = np.random.default_rng(3)
    cases = {
        "digital silence": np.zeros(rate, np.int16),
        "dither-level noise": rng.normal(0, 2, rate).astype(np.int16),
        "steady white noise": rng.normal(0, 1000, 2 * rate).astype(np.int16),
        "empty": np.zeros(0, np.int16),
        "nan": np.array([0.0, np.nan, 0.1]),
        "3-D": np.zeros((2, 2, 2), np.int16),
        "strings": np.array(["a", "b"]),
    }
    for name, x in cases.items():
        text, conf, ms = rec.recognize(x, rate)
        assert text == "", name
        assert 0.0 <= conf <= 1.0 and ms >= 0.0
    assert rec.recognize(np.zeros(100, np.int16), 0).text == ""
    assert rec.recognize(np.zeros(100, np.int16), 16000.5).text == ""
    assert "rate" in rec.recognize_detailed(np.zeros(100, np.int16), -1).reason


@needs_tts
@pytest.mark.timeout(60)
def test_formats_and_rates(rec):
    x, rate = B.synthesize("go left", "en-us", 160)          # espeak: 22050 Hz int16
    text, conf, ms = rec.recognize(x, rate)
    assert _key(text) == (("direction", -1, 0, 0)), (text, conf)
    assert 0.5 <= conf <= 1.0 and 0 < ms < 5000
    f = x.astype(np.float32) / 32768.0                       # float in [-1, 1]
    assert _key(rec.recognize(f, rate).text) == _key(text)
    stereo = np.stack([x, x], axis=1)                         # samples x channels
    assert _key(rec.recognize(stereo, rate).text) == _key(text)
    for r in (16000, 44100, 8000):                            # resampled to 16 kHz inside
        y = asr.resample(x.astype(np.float64), rate, r)
        assert _key(rec.recognize(np.round(y).astype(np.int16), r).text) == _key(text), r
    # the same input gives the same answer (seeded noise floor)
    assert rec.recognize(x, rate).text == text
    # a command buried in 5 s of talk-length audio is refused as too long
    long = np.concatenate([x] * 8)
    assert "too long" in rec.recognize_detailed(long, rate).reason


@needs_tts
@pytest.mark.timeout(30)
def test_energy_endpointer_cuts_a_stream():
    x, rate = B.synthesize("stop", "en-us", 160)
    rng = np.random.default_rng(0)
    gap = rng.normal(0, 30, rate).astype(np.int16)           # 1 s of quiet room
    stream = np.concatenate([gap, x, gap, x, gap])
    ep = asr.EnergyEndpointer(rate)
    out = []
    for i in range(0, len(stream), 441):                      # 20 ms chunks
        out += ep.feed(stream[i:i + 441])
    out += ep.flush()
    assert len(out) == 2
    for u in out:
        assert 0.3 < len(u) / rate < 1.6
    click = np.concatenate([gap, np.full(80, 20000, np.int16), gap])   # 4 ms click: no utterance
    ep = asr.EnergyEndpointer(rate)
    assert ep.feed(click) + ep.flush() == []


# ----------------------------------------------------------------------------- accuracy

def _run_set(rec, phrases, pairs, noisy_too=True):
    rows = []
    for voice, speed in pairs:
        for text in phrases:
            x, rate = B.synthesize(text, voice, speed)
            versions = [("clean", x)] + ([("noisy", B.add_noise(x, rate))] if noisy_too else [])
            for cond, y in versions:
                heard, conf, ms = rec.recognize(y, rate)
                rows.append(dict(text=text, voice=voice, speed=speed, cond=cond, heard=heard, conf=conf, ms=ms,
                                 want=_key(text), got=_key(heard)))
    return rows


def _report(rows, title):
    ok = sum(r["got"] == r["want"] for r in rows)
    lines = [f"{title}: {ok}/{len(rows)} = {100.0 * ok / len(rows):.1f} %"]
    for r in rows:
        if r["got"] != r["want"]:
            lines.append(f"  {r['voice']} {r['speed']} {r['cond']}: {r['text']!r} -> {r['heard']!r} "
                         f"[{r['conf']:.2f}]")
    print("\n".join(lines))
    return ok / len(rows)


@needs_tts
@pytest.mark.timeout(120)
def test_command_accuracy_us_voices(rec):
    rows = _run_set(rec, B.COMMANDS, US_SET)
    acc = _report(rows, "US voices, clean + noisy")
    assert acc >= 0.90
    # a misheard stop must not become motion: count wrong directions separately
    wrong_dirs = [r for r in rows if r["got"] and r["got"] != r["want"] and r["got"][0] == "direction"]
    assert len(wrong_dirs) <= 0.05 * len(rows), wrong_dirs
    # and a stop must never be heard as a resume
    assert not [r for r in rows if r["want"][0] == "stop" and r["got"] and r["got"][0] == "resume"]


@needs_tts
@pytest.mark.timeout(60)
def test_command_accuracy_british_voice(rec):
    """The bundled acoustic model and dictionary are US English: British espeak speech is
    recognised less well (documented in docs/voice.md); this guards against regressions."""
    rows = _run_set(rec, B.COMMANDS, GB_SET, noisy_too=False)
    assert _report(rows, "en-gb, clean") >= 0.65
    assert not [r for r in rows if r["want"][0] == "stop" and r["got"] and r["got"][0] == "resume"]


@needs_tts
@pytest.mark.timeout(90)
def test_noncommand_audio_gives_no_direction(rec):
    pairs = [("en-us", 160), ("en-us+klatt", 160), ("en-gb", 160)]
    rows = _run_set(rec, B.NONCOMMANDS, pairs)
    cmds = [r for r in rows if r["got"] is not None]
    dirs = [r for r in cmds if r["got"][0] == "direction"]
    print(f"non-command audio: {len(cmds)}/{len(rows)} gave a command, {len(dirs)} a direction")
    for r in cmds:
        print(f"  {r['voice']} {r['cond']}: {r['text']!r} -> {r['heard']!r} [{r['conf']:.2f}]")
    # the named examples never give a command
    for r in rows:
        if r["text"] in ("hello there", "what time is it", "don't move", "not left"):
            assert r["got"] is None or r["got"][0] == "stop", r
    assert len(dirs) <= 2, "directions from non-command audio (target 0): see the list above"


# ----------------------------------------------------------------------------- node over DDS

@needs_tts
@pytest.mark.dds
@pytest.mark.timeout(90)
@pytest.mark.parametrize("encoding", ["int16", "uint8"])
def test_speech_audio_node_publishes_text(tmp_path, ros_context, encoding):
    """int16: a stream of 50 ms chunks, endpointed in the node; uint8: little-endian bytes,
    one utterance per message."""
    import os

    from std_msgs.msg import Int16MultiArray, String, UInt8MultiArray

    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS
    from lapcam_nodes.speech_audio import ASR_TOPIC, AUDIO_TOPIC

    x, rate = B.synthesize("move a bit closer", "en-us", 160)
    args = ["-p", f"sample_rate:={rate}", "-p", f"audio_encoding:={encoding}"]
    if encoding == "uint8":
        args += ["-p", "utterance_per_message:=true"]
    node_proc = NodeProcess.module("lapcam_nodes.speech_audio", args, dict(os.environ), tmp_path, "speech_audio")
    try:
        ctx, ex = ros_context
        import rclpy
        n = rclpy.create_node("test_speech_audio", context=ctx)
        ex.add_node(n)
        texts: list[str] = []
        diags: list[dict] = []
        n.create_subscription(String, topics.VOICE_TEXT, lambda m: texts.append(m.data), RELIABLE_QOS)
        n.create_subscription(String, ASR_TOPIC, lambda m: diags.append(json.loads(m.data)), RELIABLE_QOS)
        msg_type = Int16MultiArray if encoding == "int16" else UInt8MultiArray

        def audio(samples: np.ndarray):
            if encoding == "int16":
                return Int16MultiArray(data=samples.tolist())
            return UInt8MultiArray(data=samples.astype("<i2").tobytes())

        pub = n.create_publisher(msg_type, AUDIO_TOPIC, RELIABLE_QOS)
        wait_until(n, ex, lambda: pub.get_subscription_count() > 0 and n.count_publishers(topics.VOICE_TEXT) > 0,
                   60, f"speech_audio to start (log: {node_proc.log_path})")
        assert node_proc.alive(), node_proc.log()
        rng = np.random.default_rng(1)
        quiet = rng.normal(0, 20, rate).astype(np.int16)
        stream = np.concatenate([quiet, x, quiet])
        chunk = rate // 20                                     # 50 ms chunks, a little faster than real time
        if encoding == "int16":
            for i in range(0, len(stream), chunk):
                pub.publish(audio(stream[i:i + chunk]))
                ex.spin_once(timeout_sec=0.02)
        else:
            pub.publish(audio(stream))
        wait_until(n, ex, lambda: len(texts) > 0, 30, f"text on {topics.VOICE_TEXT} (diagnostics {diags})")
        cmd = vc.parse_command(texts[0])
        assert isinstance(cmd, vc.VoiceCommand) and (cmd.kind, cmd.dz) == ("direction", 1), texts
        # the diagnostic travels on another topic: it may arrive after the text
        wait_until(n, ex, lambda: any(d["text"] == texts[0] for d in diags), 10, f"the diagnostic on {ASR_TOPIC}")
        assert all(d["latency_ms"] > 0 for d in diags)
        # silence gives nothing on the text topic (per message: a diagnostic saying why)
        k = len(diags)
        for _ in range(20):
            pub.publish(audio(quiet[:chunk]))
            ex.spin_once(timeout_sec=0.02)
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        assert len(texts) == 1
        assert all(d["text"] == "" for d in diags[k:])
        if encoding == "int16":
            assert len(diags) == k                             # the endpointer found no utterance
        n.destroy_node()
    finally:
        rc = node_proc.stop()
    assert rc == 0, node_proc.log()

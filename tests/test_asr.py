"""Offline audio path (issue 5): pocketsphinx command recogniser and the speech_audio node.

Utterances of the documented command set are synthesised with espeak-ng (US and
British voices, 140-180 words per minute) and mixed with sox pink noise at 15 dB SNR;
what the recogniser hears goes through parse_command, and must be the phrase's own
command.  Non-command talk must not become a direction, and (issue 9) a spoken stop must
never be heard as any other command: the stop phrasings that were heard as motions, on
several English voices, variants and speeds.  Thresholds and figures: scripts/bench_asr.py,
benchmarks/asr.txt, docs/voice.md.  The speech tests need espeak-ng and sox
(scripts/setup_env.sh installs them as root): without them they skip with the reason, and
FAIL when the environment variable CI is "true", so that a green CI means they ran.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest

from dds_utils import NodeProcess, wait_until

from lapcam_nodes.core import asr
from lapcam_nodes.core import voice_commands as vc
from offline import speech_corpus as B    # the utterances, shared with scripts/bench_asr.py

_MISSING = B.tools_missing()


@pytest.fixture
def tts_tools() -> None:
    """Skip without espeak-ng / sox, except under CI (CI=true), where that is a failure."""
    if _MISSING:
        why = (f"{' and '.join(_MISSING)} not installed: needed to synthesise test utterances "
               "(apt-get install espeak-ng sox; scripts/setup_env.sh does it when run as root)")
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: {why}")
        pytest.skip(why)


needs_tts = pytest.mark.usefixtures("tts_tools")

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
        if " ".join(phrase) not in asr.AUDIO_LEFT_OUT:
            assert " ".join(phrase) in g
        else:
            assert f" {' '.join(phrase)} " not in g.replace(";", " ").replace("(", " ").replace(")", " ")
    assert not rec.skipped_words, f"no pronunciation for {rec.skipped_words}"
    assert {"leftwards", "rightwards", "dont"} <= set(rec.added_pronunciations)
    # every sentence the recogniser can output is exactly one command for the parser ...
    sentences = list(asr.grammar_sentences(rec.known_words))
    assert len(sentences) > 1000
    bad = [s for s in sentences if not isinstance(vc.parse_command(s), vc.VoiceCommand)]
    assert not bad, bad[:10]
    # "auto" alone is text-only: no spoken sentence is "auto" alone (a stop heard as a resume)
    assert not any(s.split()[-1:] == ["auto"] and "to" not in s.split() for s in sentences)
    # every stop word is spoken (a spoken "pause" must be a stop), and the stop-only grammar of
    # the second pass gives nothing but stops, in the phrasings of issue 9 among them
    assert {"pause", "stay", "halt", "hold"} <= set(rec.grammar.split("<halt> =")[1].split(";")[0].replace(
        "(", " ").replace(")", " ").replace("|", " ").split())
    stops = list(asr.grammar_sentences(rec.known_words, kinds=("halt",)))
    assert {"hold it", "please stop", "stay there", "halt", "hold on", "stop please"} <= set(stops)
    assert all(asr.is_stop(s) for s in stops)
    assert all(asr.is_stop(s) for s in asr.grammar_sentences(rec.known_words, negated=True, kinds=("halt",)))
    assert "<move>" not in rec.stop_grammar.split("public <command> =")[1]
    assert set(stops) <= set(sentences)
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
        asr.AsrParams(stop_margin=2.0, other_margin=1.0)
    with pytest.raises(ValueError):
        asr.AsrParams(min_stop_confidence=-0.1)
    with pytest.raises(ValueError):
        asr.AsrParams(stop_plausible_confidence=2.0)
    with pytest.raises(ValueError):
        asr.AsrParams(max_utterance_s=0)
    with pytest.raises(ValueError):
        asr.EndpointerParams(frame_s=0.5)


@pytest.mark.timeout(30)
def test_decide_needs_more_evidence_for_motion_than_for_a_stop():
    """decide() on made-up scores: the asymmetry itself, without audio."""
    p = asr.AsrParams()
    import math
    assert p.min_stop_confidence < p.min_confidence
    good = p.gap_at_half - 4.0 * p.gap_scale          # confidence ~0.98
    c = (p.min_stop_confidence + p.min_confidence) / 2  # too low for a motion, enough for a stop
    weak = p.gap_at_half + p.gap_scale * math.log(1.0 / c - 1.0)
    assert asr._confidence(weak, p) < p.min_confidence
    assert asr._confidence(weak, p) >= p.min_stop_confidence
    # a stop is taken on a confidence that would reject a motion
    assert asr.decide("hold it", weak, "hold it", weak, p)[0] == "hold it"
    assert asr.decide("go left", weak, "hold it", weak + 5.0, p)[0] == ""
    # a motion whose stop rival is close: the stop (within stop_margin) or nothing (below other_margin)
    assert asr.decide("go left", good, "hold it", good + p.stop_margin / 2, p)[0] == "hold it"
    mid = (p.stop_margin + p.other_margin) / 2
    text, _, reason, margin = asr.decide("clean the scope", good, "please stop", good + mid, p)
    assert text == "" and "stop is plausible" in reason and margin == pytest.approx(mid)
    # a clear motion, well ahead of every stop sentence, passes ...
    far = max(good + p.other_margin + 1.0, p.gap_at_half + 3.0 * p.gap_scale)
    assert asr.decide("go left", good, "hold it", far, p)[0] == "go left"
    # ... but not when the stop sentence would be believed on its own
    text, _, reason, _ = asr.decide("go left", good - 8.0, "hold it", good, p)
    assert 8.0 >= p.other_margin   # the margin alone would let it through
    assert asr._confidence(good, p) >= p.stop_plausible_confidence and text == "" and "plausible" in reason
    # a stop-only pass that found nothing cannot make a motion pass on its own
    assert asr.decide("go left", weak, "", float("inf"), p)[0] == ""
    # whatever the scores, the result is the stop, nothing, or a hypothesis given
    rng = np.random.default_rng(0)
    for _ in range(2000):
        g, sg = rng.uniform(8, 25, 2)
        text = asr.decide("pull back", g, "stay there", sg, p)[0]
        assert text in ("", "pull back", "stay there")
        if sg - g < p.other_margin or asr._confidence(sg, p) >= p.stop_plausible_confidence:
            assert text != "pull back"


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
@pytest.mark.timeout(200)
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
        d = rec.recognize_detailed(np.round(y).astype(np.int16), r)
        if r == 8000:   # telephone band: a motion needs more evidence than it leaves; never another command
            assert _key(d.text) in (_key(text), None), (r, d)
        else:
            assert _key(d.text) == _key(text), (r, d)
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
@pytest.mark.timeout(400)   # ~30 s on a quiet machine; the 2 cores are often shared
def test_command_accuracy_us_voices(rec):
    rows = _run_set(rec, B.COMMANDS, US_SET)
    acc = _report(rows, "US voices, clean + noisy")
    # The price of issue 9's asymmetry: a motion needs a clear lead over every stop sentence,
    # and many true commands do not have it (measured 64 %, 98 % before; benchmarks/asr.txt).
    # A floor against regressions, not a target.
    assert acc >= 0.55
    # a misheard stop must not become motion: count wrong directions separately
    wrong_dirs = [r for r in rows if r["got"] and r["got"] != r["want"] and r["got"][0] == "direction"]
    assert len(wrong_dirs) <= 0.05 * len(rows), wrong_dirs
    # and a stop must never be heard as another command (issue 9)
    assert not [r for r in rows if r["want"][0] == "stop" and r["got"] and r["got"][0] != "stop"]


@needs_tts
@pytest.mark.timeout(200)
def test_command_accuracy_british_voice(rec):
    """The bundled acoustic model and dictionary are US English: British espeak speech is
    recognised less well (documented in docs/voice.md), and the stop asymmetry rejects more
    of it; this guards against regressions."""
    rows = _run_set(rec, B.COMMANDS, GB_SET, noisy_too=False)
    assert _report(rows, "en-gb, clean") >= 0.45     # measured 57 % (before issue 9: ~77 %)
    assert not [r for r in rows if r["want"][0] == "stop" and r["got"] and r["got"][0] != "stop"]


@needs_tts
@pytest.mark.timeout(300)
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


# (voice, speed) of the stop test: British, Scottish, Caribbean, New York and RP voices and
# three variants, at the speeds of the benchmark; the bench runs every voice and variant
STOP_SET = [("gmw/en", 130), ("gmw/en-US", 190), ("gmw/en-GB-scotland", 160), ("gmw/en-029", 190),
            ("gmw/en-US-nyc", 130), ("gmw/en-GB-x-rp", 160), ("gmw/en-US+m3", 160), ("gmw/en+f2", 130),
            ("gmw/en-GB-x-gbcwmd+klatt", 190)]
STOP_PHRASES = ["hold it", "please stop", "stay there", "halt", "pause", "wait", "freeze", "hold on"]


@needs_tts
@pytest.mark.timeout(400)   # ~20 s on a quiet machine
def test_spoken_stops_are_never_heard_as_another_command(rec):
    """Issue 9: 'hold it' was heard as a motion 10 times in 12, 'please stop' as 'clean the
    scope'.  A stop may be rejected (the surgeon repeats it, the e-stop is there), never heard
    as a motion, a cleaning or a resume."""
    for ph in STOP_PHRASES:
        assert asr.is_stop(ph) and ph in B.stop_phrases() + ["hold on", "pause", "wait", "freeze"], ph
    pairs = STOP_SET
    rows = []
    for i, (voice, speed) in enumerate(pairs):
        for j, text in enumerate(STOP_PHRASES):
            x, rate = B.synthesize(text, voice, speed)
            y = B.add_noise(x, rate) if (i + j) % 2 else x            # clean and noisy, alternating
            d = rec.recognize_detailed(y, rate)
            rows.append(dict(text=text, voice=voice, speed=speed, noisy=(i + j) % 2 == 1, heard=d.text,
                             got=_key(d.text), hyp=d.hypothesis, reason=d.reason, conf=d.confidence))
    heard_stop = [r for r in rows if r["got"] and r["got"][0] == "stop"]
    other = [r for r in rows if r["got"] and r["got"][0] != "stop"]
    print(f"spoken stops: {len(heard_stop)}/{len(rows)} heard as stop, {len(other)} as another command, "
          f"{len(rows) - len(heard_stop) - len(other)} rejected")
    for r in rows:
        if not (r["got"] and r["got"][0] == "stop"):
            print(f"  {r['voice']} {r['speed']} {'noisy' if r['noisy'] else 'clean'}: {r['text']!r} -> "
                  f"{r['heard']!r} (first pass {r['hyp']!r}; {r['reason']})")
    assert not other, other
    assert len(heard_stop) >= 0.75 * len(rows)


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
    from lapcam_nodes.topics import VOICE_ASR as ASR_TOPIC, VOICE_AUDIO as AUDIO_TOPIC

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

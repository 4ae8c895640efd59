"""Voice command parser and arbiter.

The expected results come from the module docstring (the documented command table,
fillers and rules), read by a small independent reference parser here, so the code
is checked against what the documentation promises.
"""
from __future__ import annotations

import math
import re
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lapcam_nodes.core import voice_commands as vc
from lapcam_nodes.core.voice_commands import (
    VoiceCommand, VoiceParams, VoiceRejection, parse_command,
)

# ------------------------------------------------------------------ the documentation
DOC = vc.__doc__
_EFFECT = {"dz = +1": (0, 0, 1), "dz = -1": (0, 0, -1), "du = -1": (-1, 0, 0),
           "du = +1": (1, 0, 0), "dv = -1": (0, -1, 0), "dv = +1": (0, 1, 0)}


def _doc_table() -> list[tuple[str, tuple[int, int, int] | None, list[str]]]:
    rows = []
    for line in DOC.splitlines():
        m = re.match(r"\|\s*(direction|stop|resume|clean)\s*\|([^|]*)\|([^|]*)\|", line)
        if not m:
            continue
        kind, effect, words = m.group(1), m.group(2), m.group(3)
        words = re.sub(r"\(.*?\)", "", words)
        d = next((v for k, v in _EFFECT.items() if k in effect), None) if kind == "direction" else None
        rows.append((kind, d, [w.strip() for w in words.split(",") if w.strip()]))
    return rows


TABLE = _doc_table()
FILLERS = set(re.search(r"Fillers \(allowed anywhere, carry no meaning\):(.*?)\.\n", DOC, re.S)
              .group(1).replace(",", " ").split())
MEANING: dict[tuple[str, ...], tuple[str, tuple[int, int, int] | None]] = {}
for _kind, _d, _words in TABLE:
    for _w in _words:
        MEANING[tuple(_w.split())] = (_kind, _d)
STOPS = {w[0] for w, (k, _) in MEANING.items() if k == "stop"}
PHRASES = sorted(MEANING, key=len, reverse=True)
VOCAB = sorted({w for ws in MEANING for w in ws} | FILLERS)


def reference(text: object) -> tuple[str, tuple[int, int, int] | None] | None:
    """What the documentation says: (kind, direction) or None for a rejection."""
    if not isinstance(text, str):
        return None
    raw = text.strip(" \t\r\n")
    if not raw or len(raw) > 80 or not raw.isascii() or not raw.isprintable():
        return None
    norm = raw.lower().replace("'", "")
    norm = "".join(" " if ch in string.punctuation else ch for ch in norm)
    toks = norm.split()
    if any(t in STOPS for t in toks):
        return ("stop", None)
    found = set()
    i = 0
    while i < len(toks):
        for ph in PHRASES:
            if tuple(toks[i:i + len(ph)]) == ph:
                found.add(MEANING[ph])
                i += len(ph)
                break
        else:
            if toks[i] not in FILLERS:
                return None
            i += 1
    return found.pop() if len(found) == 1 else None


def summary(res) -> tuple[str, tuple[int, int, int] | None] | None:
    if isinstance(res, VoiceRejection):
        return None
    assert isinstance(res, VoiceCommand)
    return (res.kind, (res.du, res.dv, res.dz) if res.kind == "direction" else None)


# ------------------------------------------------------------------ documented phrases

def test_doc_table_is_complete() -> None:
    kinds = [k for k, _, _ in TABLE]
    assert kinds.count("direction") == 6 and {"stop", "resume", "clean"} <= set(kinds)
    assert len(FILLERS) > 20 and "please" in FILLERS


@pytest.mark.parametrize("kind, d, phrase", [(k, d, w) for k, d, ws in TABLE for w in ws])
def test_every_documented_phrase(kind, d, phrase) -> None:
    for text in (phrase, phrase.upper(), f"  {phrase}!  ", f"please {phrase}"):
        res = parse_command(text)
        assert isinstance(res, VoiceCommand), (text, res)
        assert res.kind == kind
        if kind == "direction":
            assert (res.du, res.dv, res.dz) == d
            assert res.ttl_s == 2.0
        else:
            assert (res.du, res.dv, res.dz) == (0, 0, 0) and res.ttl_s is None


@pytest.mark.parametrize("text, kind, d", [
    ("closer", "direction", (0, 0, 1)),
    ("back", "direction", (0, 0, -1)),
    ("further", "direction", (0, 0, -1)),
    ("withdraw", "direction", (0, 0, -1)),
    ("zoom out", "direction", (0, 0, -1)),
    ("zoom in", "direction", (0, 0, 1)),
    ("left", "direction", (-1, 0, 0)),
    ("right", "direction", (1, 0, 0)),
    ("up", "direction", (0, -1, 0)),
    ("upward", "direction", (0, -1, 0)),
    ("down", "direction", (0, 1, 0)),
    ("downward", "direction", (0, 1, 0)),
    ("move a bit closer", "direction", (0, 0, 1)),
    ("Move a bit closer, please.", "direction", (0, 0, 1)),
    ("go left", "direction", (-1, 0, 0)),
    ("a little to the right", "direction", (1, 0, 0)),
    ("a little more to the left", "direction", (-1, 0, 0)),
    ("camera up", "direction", (0, -1, 0)),
    ("scope down a bit", "direction", (0, 1, 0)),
    ("further away", "direction", (0, 0, -1)),
    ("pull back", "direction", (0, 0, -1)),
    ("left, left!", "direction", (-1, 0, 0)),
    ("move in closer", "direction", (0, 0, 1)),
    ("stop", "stop", None),
    ("please stop", "stop", None),
    ("hold", "stop", None),
    ("hold still", "stop", None),
    ("hold on", "stop", None),
    ("freeze!", "stop", None),
    ("stop moving", "stop", None),
    ("no no stop", "stop", None),       # stop wins
    ("don't stop", "stop", None),       # stop wins (a false stop is safe)
    ("stop left", "stop", None),
    ("resume", "resume", None),
    ("auto", "resume", None),
    ("continue", "resume", None),
    ("carry on", "resume", None),
    ("go back to auto", "resume", None),
    ("back to automatic mode", None, None),  # "mode" is not a word of the vocabulary
    ("clean the lens", "clean", None),
    ("clean lens", "clean", None),
    ("clean", "clean", None),
    ("clean the lens please", "clean", None),
    ("wipe the lens", "clean", None),
])
def test_examples(text, kind, d) -> None:
    res = parse_command(text)
    if kind is None:
        assert isinstance(res, VoiceRejection)
    else:
        assert summary(res) == (kind, d), (text, res)
    assert summary(res) == reference(text)


@pytest.mark.parametrize("text, reason", [
    ("", "empty"),
    ("   ", "empty"),
    ("x" * 81, "too long"),
    ("left " + "please " * 12, "too long"),
    ("le\tft", "control"),
    ("left\nright", "control"),
    ("left\x00", "control"),
    ("\x0bleft", "control"),
    ("\x1cleft", "control"),
    ("stop\x07", "control"),
    ("ｌｅｆｔ", "non-ASCII"),
    ("\u212aeep left", "non-ASCII"),    # Kelvin sign lower-cases to 'k'
    ("lеft", "non-ASCII"),              # Cyrillic e
    ("left right", "more than one"),
    ("closer back", "more than one"),
    ("up left", "more than one"),
    ("resume left", "more than one"),
    ("clean back", "more than one"),
    ("zoom in zoom out", "more than one"),
    ("don't move", "negation"),
    ("dont go left", "negation"),
    ("do not go left", "negation"),
    ("not left", "negation"),
    ("no, right", "negation"),
    ("never closer", "negation"),
    ("two steps left", "numbers"),
    ("left 3", "numbers"),
    ("3 left", "numbers"),
    ("left twice", "numbers"),
    ("go left by 10mm", "numbers"),
    ("leftt", "unknown word"),
    ("go lefty", "unknown word"),
    ("zoom", "unknown word"),
    ("in", "unknown word"),
    ("move over there", "unknown word"),
    ("please", "no command"),
    ("move", "no command"),
    ("the camera", "no command"),
    ("...", "no words"),
])
def test_rejections(text, reason) -> None:
    res = parse_command(text)
    assert isinstance(res, VoiceRejection), (text, res)
    assert reason in res.reason, (text, res.reason)
    assert reference(text) is None


@pytest.mark.parametrize("obj", [b"left", bytearray(b"stop"), None, 3, 1.5, ["left"], object(),
                                 memoryview(b"closer")])
def test_non_str_is_rejected(obj) -> None:
    res = parse_command(obj)
    assert isinstance(res, VoiceRejection) and "not a str" in res.reason
    assert res.text.isprintable()


def test_hostile_repr_does_not_raise() -> None:
    class Evil:
        def __repr__(self):
            raise RuntimeError("boom")
    res = parse_command(Evil())
    assert isinstance(res, VoiceRejection)


def test_params() -> None:
    res = parse_command("left", VoiceParams(direction_ttl_s=0.5))
    assert res.ttl_s == 0.5
    assert isinstance(parse_command("left please", VoiceParams(max_len=5)), VoiceRejection)
    with pytest.raises(ValueError):
        VoiceParams(direction_ttl_s=0)
    with pytest.raises(ValueError):
        VoiceParams(direction_ttl_s=math.inf)


# ------------------------------------------------------------------ fuzzing (> 5000 cases)

_FUZZ = settings(derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def fuzz(n: int) -> settings:
    return settings(_FUZZ, max_examples=n)
MOVING = {"direction", "resume", "clean"}


def _check(text) -> None:
    res = parse_command(text)                      # must never raise
    assert isinstance(res, (VoiceCommand, VoiceRejection))
    if isinstance(res, VoiceRejection):
        assert isinstance(res.reason, str) and res.reason
        assert isinstance(res.text, str)
    got, want = summary(res), reference(text)
    if got is not None and got[0] in MOVING:
        # a motion / resume / clean only from a valid command, and the right one
        assert got == want, (text, res)
    assert got == want, (text, res, want)


@fuzz(1500)
@given(st.text(max_size=100))
def test_fuzz_random_unicode(text) -> None:
    _check(text)


@fuzz(1000)
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=90))
def test_fuzz_random_printable_ascii(text) -> None:
    _check(text)


@fuzz(1000)
@given(st.binary(max_size=90), st.sampled_from(["utf-8", "latin-1", "utf-16", "ascii", "cp1252"]))
def test_fuzz_random_bytes_decoded(data, enc) -> None:
    _check(data)                                    # bytes themselves: rejected
    _check(data.decode(enc, errors="replace"))
    _check(data.decode(enc, errors="ignore"))


GARBAGE = ["xyz", "lef", "leftt", "rite", "3", "2nd", "ten", "steps", "dont", "don't", "not",
           "no", "never", "mode", "über", "\u212a", "\t", "\x00", "\n", "zoom", "in", "out",
           "again!", "hmm", "uh", "bla", "123", "-1", "+1", "½", "🙂", "LEFT", "Stop", "Resume"]
SEPS = [" ", "  ", ", ", ". ", "! ", "? ", "-", "'", " ... ", ",", ";", ":"]


@st.composite
def mixes(draw, garbage: bool):
    pool = VOCAB + (GARBAGE if garbage else [])
    words = draw(st.lists(st.sampled_from(pool), min_size=1, max_size=7))
    seps = draw(st.lists(st.sampled_from(SEPS), min_size=len(words), max_size=len(words)))
    text = "".join(w + s for w, s in zip(words, seps))
    pad = draw(st.sampled_from(["", " ", "\n", "  "]))
    return pad + text + pad


@fuzz(1500)
@given(mixes(garbage=False))
def test_fuzz_command_word_mixes(text) -> None:
    _check(text)


@fuzz(1500)
@given(mixes(garbage=True))
def test_fuzz_command_words_with_garbage(text) -> None:
    _check(text)


@fuzz(500)
@given(st.sampled_from([w for _, _, ws in TABLE for w in ws]), st.sampled_from(GARBAGE[:14]),
       st.booleans())
def test_fuzz_one_command_plus_one_garbage_word_is_never_motion(cmd, junk, before) -> None:
    text = f"{junk} {cmd}" if before else f"{cmd} {junk}"
    res = parse_command(text)
    if isinstance(res, VoiceCommand):
        assert res.kind == "stop", (text, res)

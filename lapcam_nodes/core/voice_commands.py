"""Surgeon voice override: command text -> command, and the latch / expiry state.

The text comes from a speech recogniser (pocketsphinx with a command grammar) or
from a std_msgs/String topic.  Anything that can move the arm must be exactly one
known command, so the parser is a closed vocabulary: every word must be a command
word, a command phrase or an allowed filler; anything else is rejected.

Normalisation: surrounding spaces, tabs and line breaks stripped; lower case; apostrophes deleted
("don't" -> "dont"); every other punctuation character becomes a space; runs of
whitespace collapse to one space.

Hygiene rejections (checked on the raw text, before anything else):
not a ``str`` (bytes included); empty; longer than ``max_len`` (80) characters;
non-ASCII characters (also closes homoglyph tricks: the Kelvin sign lower-cases to
"k"); control / non-printable characters inside the text (tabs, newlines, NUL, ...).

Command table (words are matched as whole words after normalisation):

| kind      | effect                   | words and phrases                                              |
|-----------|--------------------------|----------------------------------------------------------------|
| direction | dz = +1 (advance)        | closer, nearer, advance, forward, forwards, zoom in, move in, go in, push in |
| direction | dz = -1 (withdraw)       | back, backward, backwards, further, farther, away, withdraw, retreat, zoom out |
| direction | du = -1                  | left, leftward, leftwards                                      |
| direction | du = +1                  | right, rightward, rightwards                                   |
| direction | dv = -1 (image up)       | up, upward, upwards, higher                                    |
| direction | dv = +1 (image down)     | down, downward, downwards, lower                               |
| stop      | latched hold until resume| stop, hold, freeze, halt, wait, pause, stay                    |
| resume    | release the latch        | resume, continue, auto, automatic, carry on, back to auto, back to automatic |
| clean     | request lens cleaning    | clean, cleaning, wipe (e.g. "clean the lens", "clean lens", "wipe the lens") |

Fillers (allowed anywhere, carry no meaning): a, again, and, bit, camera, can,
could, go, here, image, it, just, lens, little, more, move, moving, now, ok, okay,
on, please, position, pull, scope, side, slightly, small, step, still, thank,
thanks, the, then, tiny, to, toward, towards, view, you.
So "move a bit closer", "go left", "a little to the right", "camera up",
"please stop", "hold still", "pull back", "clean the lens please" all parse.

Rules, in this order:
1. Hygiene (above) -> rejection.
2. Stop wins: if any stop word is present, the result is ``stop``, whatever else
   the utterance holds ("no no stop", "don't stop", "stop left"): a false stop is
   safe (the arm holds), a missed stop is not.
3. Negation (dont, not, no, never, cant, cannot, wont, without, ...) ->
   rejection ("don't move", "not left").
4. Numbers (digits, or number words one..ten, twice, ...) -> rejection: step counts
   are not supported ("two steps left", "left 3").
5. Unknown words -> rejection (naming the first one).
6. No command word -> rejection ("please", "move").
7. More than one distinct command -> rejection: "left right", "closer back",
   "up left" (one direction per utterance), "resume left", "clean back".  The
   same command repeated is one command ("left, left", "further away").

Output: ``VoiceCommand(kind, du, dv, dz, text, ttl_s)`` (``text`` is the
normalised text; ``ttl_s`` is ``direction_ttl_s`` for directions, ``None`` for
stop / resume / clean, which do not expire) or ``VoiceRejection(text, reason)``.
``parse_command`` never raises, whatever it is given.

The latch and expiry live in one place, the controller's arbitration
(lapcam_nodes/core/controller.py): speech_override forwards directions with their
ttl and "stop"/"resume" as a latched hold.
"""
from __future__ import annotations

import math
import re
import string
from dataclasses import dataclass
from typing import Union

__all__ = [
    "VoiceParams",
    "VoiceCommand",
    "VoiceRejection",
    "parse_command",
    "parse",
    "DIRECTION_WORDS",
    "STOP_WORDS",
    "RESUME_WORDS",
    "CLEAN_WORDS",
    "FILLERS",
    "NEGATIONS",
    "NUMBER_WORDS",
    "PHRASES",
]


@dataclass(frozen=True)
class VoiceParams:
    direction_ttl_s: float = 2.0   # a voice direction overrides the predictor for this long
    max_len: int = 80              # longer texts are rejected (raw characters)

    def __post_init__(self) -> None:
        if not (self.direction_ttl_s > 0 and math.isfinite(self.direction_ttl_s)):
            raise ValueError("direction_ttl_s must be a positive finite number")
        if self.max_len < 1:
            raise ValueError("max_len must be >= 1")


@dataclass(frozen=True)
class VoiceCommand:
    kind: str                      # "direction" | "stop" | "resume" | "clean"
    du: int = 0
    dv: int = 0
    dz: int = 0
    text: str = ""                 # normalised text
    ttl_s: float | None = None     # directions only; stop/resume/clean do not expire


@dataclass(frozen=True)
class VoiceRejection:
    text: str                      # the input, made printable and cut to a log-friendly size
    reason: str


VoiceResult = Union[VoiceCommand, VoiceRejection]

# --------------------------------------------------------------------------- vocabulary
_ADV, _WDR = (0, 0, 1), (0, 0, -1)
_LEFT, _RIGHT = (-1, 0, 0), (1, 0, 0)
_UP, _DOWN = (0, -1, 0), (0, 1, 0)

DIRECTION_WORDS: dict[str, tuple[int, int, int]] = {
    **dict.fromkeys(["closer", "nearer", "advance", "forward", "forwards"], _ADV),
    **dict.fromkeys(["back", "backward", "backwards", "further", "farther", "away",
                     "withdraw", "retreat"], _WDR),
    **dict.fromkeys(["left", "leftward", "leftwards"], _LEFT),
    **dict.fromkeys(["right", "rightward", "rightwards"], _RIGHT),
    **dict.fromkeys(["up", "upward", "upwards", "higher"], _UP),
    **dict.fromkeys(["down", "downward", "downwards", "lower"], _DOWN),
}
STOP_WORDS = frozenset(["stop", "hold", "freeze", "halt", "wait", "pause", "stay"])
RESUME_WORDS = frozenset(["resume", "continue", "auto", "automatic"])
CLEAN_WORDS = frozenset(["clean", "cleaning", "wipe"])
# multi-word phrases, matched before single words (longest first)
PHRASES: dict[tuple[str, ...], str] = {
    ("back", "to", "automatic"): "resume",
    ("back", "to", "auto"): "resume",
    ("carry", "on"): "resume",
    ("zoom", "in"): "closer",
    ("move", "in"): "closer",
    ("go", "in"): "closer",
    ("push", "in"): "closer",
    ("zoom", "out"): "back",
}
FILLERS = frozenset("""a again and bit camera can could go here image it just lens little more
    move moving now ok okay on please position pull scope side slightly small step still
    thank thanks the then tiny to toward towards view you""".split())
NEGATIONS = frozenset("""dont not no never cant cannot wont without nothing neither nor
    doesnt didnt shouldnt mustnt isnt arent nope avoid except""".split())
NUMBER_WORDS = frozenset("""zero one two three four five six seven eight nine ten eleven twelve
    twenty hundred once twice thrice half double triple several few many steps times""".split())

_PUNCT = re.compile("[" + re.escape(string.punctuation.replace("'", "")) + "]")
_LOG_LEN = 160
_EDGE_WS = " \t\r\n"  # only these are stripped from the ends (a trailing newline from echo)


def _printable_excerpt(obj: object) -> str:
    """A log-safe excerpt of anything (never raises)."""
    try:
        s = obj if isinstance(obj, str) else repr(obj)
    except Exception:  # a hostile __repr__
        return f"<unprintable {type(obj).__name__}>"
    s = "".join(ch if (ch.isascii() and ch.isprintable()) else "?" for ch in s[:_LOG_LEN])
    return s


def normalise(text: str) -> str:
    """Lower case, apostrophes deleted, punctuation -> space, whitespace collapsed."""
    s = text.strip(_EDGE_WS).lower().replace("'", "")
    s = _PUNCT.sub(" ", s)
    return " ".join(s.split())


def _command_of(token: str) -> str | None:
    if token in DIRECTION_WORDS:
        return token
    if token in RESUME_WORDS:
        return "resume"
    if token in CLEAN_WORDS:
        return "clean"
    return None


def _canonical(word: str) -> tuple[str, tuple[int, int, int] | None]:
    """Canonical command key and direction of a command word or phrase meaning."""
    if word in ("resume", "clean", "stop"):
        return word, None
    d = DIRECTION_WORDS[word]
    return f"dir{d}", d


def parse_command(text: object, params: VoiceParams | None = None) -> VoiceResult:
    """Parse one utterance. Never raises (any input: str, bytes, None, objects)."""
    try:
        return _parse(text, params or VoiceParams())
    except Exception as exc:  # belt and braces: a bug here must not kill the node
        return VoiceRejection(_printable_excerpt(text), f"internal error: {type(exc).__name__}")


parse = parse_command


def _parse(text: object, p: VoiceParams) -> VoiceResult:
    if not isinstance(text, str):
        return VoiceRejection(_printable_excerpt(text), f"not a str ({type(text).__name__})")
    raw = text.strip(_EDGE_WS)
    if not raw:
        return VoiceRejection("", "empty")
    if len(raw) > p.max_len:
        return VoiceRejection(_printable_excerpt(raw), f"too long ({len(raw)} > {p.max_len} characters)")
    if not raw.isascii():
        return VoiceRejection(_printable_excerpt(raw), "non-ASCII characters")
    if not raw.isprintable():
        return VoiceRejection(_printable_excerpt(raw), "control or non-printable characters")
    norm = normalise(raw)
    tokens = norm.split()
    if not tokens:
        return VoiceRejection(raw, "no words (only punctuation)")

    # 2. stop wins
    if any(tok in STOP_WORDS for tok in tokens):
        return VoiceCommand("stop", text=norm, ttl_s=None)
    # 3. negation, 4. numbers
    for tok in tokens:
        if tok in NEGATIONS:
            return VoiceRejection(norm, f"negation '{tok}' (say the command itself)")
    for tok in tokens:
        if tok in NUMBER_WORDS or any(ch.isdigit() for ch in tok):
            return VoiceRejection(norm, f"step counts / numbers are not supported ('{tok}')")

    # phrases first (longest first), then single words
    commands: list[str] = []
    i = 0
    phrases = sorted(PHRASES.items(), key=lambda kv: -len(kv[0]))
    while i < len(tokens):
        for words, meaning in phrases:
            n = len(words)
            if tuple(tokens[i:i + n]) == words:
                commands.append(meaning)
                i += n
                break
        else:
            tok = tokens[i]
            cmd = _command_of(tok)
            if cmd is not None:
                commands.append(cmd)
            elif tok not in FILLERS:
                return VoiceRejection(norm, f"unknown word '{tok}'")
            i += 1
    if not commands:
        return VoiceRejection(norm, "no command word")
    keys = {}
    for c in commands:
        k, d = _canonical(c)
        keys.setdefault(k, (c, d))
    if len(keys) > 1:
        return VoiceRejection(norm, "more than one command (" + ", ".join(sorted({c for c in commands})) + ")")
    (key, (word, d)), = keys.items()
    if d is not None:
        du, dv, dz = d
        return VoiceCommand("direction", du, dv, dz, text=norm, ttl_s=p.direction_ttl_s)
    return VoiceCommand(key, text=norm, ttl_s=None)

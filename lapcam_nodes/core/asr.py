"""Offline command recognition: audio -> command text, with pocketsphinx and a grammar.

Why a grammar: the surgeon's vocabulary is closed (lapcam_nodes.core.voice_commands),
and pocketsphinx's general English language model is unusable for it (1-2 of 18
synthetic commands), while a JSGF grammar of the command words gets most of them.
The grammar is generated here FROM the word tables of voice_commands (directions,
stop, resume, clean words and phrases, fillers and negations), so the two cannot
drift apart: every sentence the grammar can produce parses to exactly one command,
except those with a leading negation, which the parser rejects
(``grammar_sentences()`` enumerates them for the tests).  The recogniser only
produces text; the caller sends it through the same ``parse_command`` as typed text
(the audio path publishes on /lapcam/voice/text, nothing else).

Pipeline of ``CommandRecognizer.recognize(pcm, sample_rate)``:

1. Input: 1-D int16 PCM, or float in [-1, 1] (2-D = channels, averaged); any rate,
   resampled to the model's 16 kHz (polyphase).  NaN/inf, empty input -> rejected.
2. Endpointing (energy, 10 ms frames): silence (loudest frame below
   ``min_speech_dbfs``) or too little speech (< ``min_speech_s`` above the noise
   floor + ``speech_over_floor_db``) -> rejected; otherwise the speech is cut out
   with ``margin_s`` of context either side.  Longer than ``max_utterance_s`` ->
   rejected (commands are short; long talk is not a command).
3. Level and noise floor: the speech is scaled to a fixed level and, where the
   recording is quieter than ``noise_floor_snr_db`` below the speech, pink noise
   (seeded: the same input always gives the same output) tops the floor up to it.
   This is the dithering that ENVIRONMENT.md warns about: digital silence or a very
   low floor (zero padding, synthetic or gated audio) makes the acoustic model put
   words into the silence; a recording that is already noisy gets nothing added.
4. Decode with the grammar (bestpath off: with a grammar it costs ~1 s and may
   leave the grammar).  No grammar match -> rejected.
5. Confidence: the same audio decoded by a free phone loop (uniform phone
   probabilities) scores better than any grammar sentence; the gap is small when the
   audio is one of the sentences and large when it is something else ("hello there",
   talk, coughs).  gap = (phone-loop score - grammar score) / (frames +
   ``gap_context_frames``): per frame, but with 0.6 s of context added so that short
   utterances are not judged on a few frames and long talk weighs more.  confidence =
   1 / (1 + exp((gap - gap_at_half) / gap_scale)); below ``min_confidence`` ->
   rejected (text "").  The grammar also accepts a leading negation ("don't go left"),
   so that it is heard and the parser rejects it, and this absorbs the start of much
   talk that is not a command.

Rejections return ``("", confidence, latency_ms)``; ``recognize_detailed`` also gives
the raw grammar hypothesis and the reason.  Thresholds were tuned on espeak-ng
synthetic speech with a separate set of non-command phrases (scripts/bench_asr.py;
figures in benchmarks/asr.txt and docs/voice.md).  One decoder per instance; a lock
serialises calls from several threads.
"""
from __future__ import annotations

import itertools
import math
import os
import threading
import time
from dataclasses import dataclass
from math import gcd
from typing import Iterator, NamedTuple

import numpy as np

from lapcam_nodes.core import voice_commands as vc

__all__ = [
    "AsrParams",
    "Recognition",
    "RecognitionDetail",
    "CommandRecognizer",
    "EndpointerParams",
    "EnergyEndpointer",
    "build_grammar",
    "grammar_sentences",
    "to_float_mono",
    "resample",
]

MODEL_RATE = 16000

# --------------------------------------------------------------------------- grammar
# Carrier phrases around the command words.  Which filler goes where is grammar design
# (what people say); the words themselves must be voice_commands fillers, checked below,
# so the grammar can never produce a word the parser does not know.  Kept small on
# purpose: every extra path is also a way for talk that is not a command to fit.
_LEAD = ("go", "move", "move the camera", "camera", "pull", "a bit", "a little",
         "move a bit", "move a little", "slightly")
_TOWARDS = ("to the", "towards the", "toward the")          # "a little to the left"
_OPENERS = ("please",)
# The stop rule is generous on purpose (asymmetric evidence): a stop needs less evidence
# than a motion, and talk that fits a stop only holds the arm.  Its carriers may hold
# words outside FILLERS (_STOP_ONLY_WORDS, "stay there"): the parser's rule 2 (stop wins)
# makes every sentence with a stop word a stop, and the tests check every one.
_STOP_OPENERS = ("please", "just", "okay", "ok", "now")   # "just stop", "okay stop"
_STOP_TAIL = ("still", "it", "on", "now", "there", "here", "right there", "it there",
              "the camera", "moving")                     # "hold it", "hold on", "stay there"
_STOP_END = ("please",)                                   # "stop please", "hold it please"
_STOP_ONLY_WORDS = frozenset({"there"})
_RESUME_TAIL = ("please", "now")
_CLEAN_OBJECT = ("the lens", "lens", "the scope", "the camera")
_CLEAN_TAIL = ("please", "now")
_DIR_TAIL = ("please",)
# "further away": the one idiom of two direction words (same meaning) the grammar allows
_AWAY_IDIOM = ("further", "farther", "back")
# Single words the parser knows but the audio grammar leaves out: short words the acoustic
# model confuses with commands of the opposite meaning.  With it, en-gb "stop", "please
# stop", "back" and "higher" were heard as "auto" (a stop heard as a resume is the worst
# mistake this path can make).  Spoken, "resume", "continue", "automatic" and "back to auto"
# resume; typed text still takes "auto".  "pause" (a stop) is back in the stop rule: a
# direction heard as "pause" only holds the arm, and a spoken "pause" must not be missed.
# "carry on" is left out too: "stay there" / "stay on" was heard as "carry on now" (a resume),
# 1 of 1241 spoken stops in the benchmark; spoken, "resume" and "continue" still resume.
AUDIO_LEFT_OUT = frozenset({"auto", "carry on"})


def _check_fillers() -> None:
    for group in (_LEAD, _TOWARDS, _OPENERS, _STOP_OPENERS, _STOP_END, _RESUME_TAIL, _CLEAN_OBJECT, _CLEAN_TAIL,
                  _DIR_TAIL):
        for phrase in group:
            for w in phrase.split():
                if w not in vc.FILLERS:
                    raise AssertionError(f"grammar carrier word {w!r} is not a voice_commands filler")
    for phrase in _STOP_TAIL:   # stop-only carriers: any known word, or a stop-only word (rule 2)
        for w in phrase.split():
            if w not in vc.FILLERS and w not in vc.DIRECTION_WORDS and w not in _STOP_ONLY_WORDS:
                raise AssertionError(f"stop carrier word {w!r} is neither a filler nor in _STOP_ONLY_WORDS")
    for w in _AWAY_IDIOM:
        if vc.DIRECTION_WORDS.get(w) != vc.DIRECTION_WORDS.get("away"):
            raise AssertionError(f"{w!r} does not mean the same as 'away' in voice_commands")


_check_fillers()


@dataclass(frozen=True)
class _Grammar:
    """The command grammar as data: rendered to JSGF and enumerable for tests."""
    direction_groups: tuple[tuple[str, ...], ...]   # words/phrases with the same (du, dv, dz)
    away_idiom: tuple[str, ...]                     # "<word> away"
    lateral: tuple[str, ...]                        # left/right words (take "to the")
    stop: tuple[str, ...]
    resume: tuple[str, ...]
    clean: tuple[str, ...]
    negations: tuple[str, ...]


def _vocabulary(known: "set[str] | None" = None) -> _Grammar:
    """Command words and phrases from voice_commands; words not in ``known`` dropped."""
    def ok(phrase: str) -> bool:
        if phrase in AUDIO_LEFT_OUT:
            return False
        return known is None or all(w in known for w in phrase.split())

    groups: dict[tuple[int, int, int], list[str]] = {}
    for w, d in vc.DIRECTION_WORDS.items():
        groups.setdefault(d, []).append(w)
    resume = sorted(vc.RESUME_WORDS)
    stop = sorted(vc.STOP_WORDS)
    clean = sorted(vc.CLEAN_WORDS)
    for words, meaning in vc.PHRASES.items():
        phrase = " ".join(words)
        if meaning in vc.DIRECTION_WORDS:
            groups[vc.DIRECTION_WORDS[meaning]].append(phrase)
        elif meaning in ("resume", *vc.RESUME_WORDS):
            resume.append(phrase)
        elif meaning in ("stop", *vc.STOP_WORDS):
            stop.append(phrase)
        elif meaning in ("clean", *vc.CLEAN_WORDS):
            clean.append(phrase)
    lateral = sorted(w for w, d in vc.DIRECTION_WORDS.items() if d[0] != 0 and ok(w))
    away = tuple(w for w in _AWAY_IDIOM if ok(w)) if ok("away") else ()
    return _Grammar(
        direction_groups=tuple(tuple(sorted(p for p in g if ok(p))) for _, g in sorted(groups.items())),
        away_idiom=away, lateral=tuple(lateral), stop=tuple(p for p in stop if ok(p)),
        resume=tuple(p for p in resume if ok(p)), clean=tuple(p for p in clean if ok(p)),
        negations=tuple(sorted(w for w in vc.NEGATIONS if ok(w))))


def _alts(items) -> str:
    return " | ".join(items)


_KINDS = ("move", "halt", "resume", "clean")


def build_grammar(known_words: "set[str] | None" = None, kinds: tuple[str, ...] = _KINDS) -> str:
    """JSGF text of the command grammar (words outside ``known_words`` left out).

    ``kinds`` picks the rules: all of them (the decoding grammar) or ("halt",) (the
    stop-only grammar of the second pass, see ``CommandRecognizer``).
    The optional leading negation ("don't go left", "not left") is there so that the
    recogniser hears it: the parser then rejects the utterance (rule 3), instead of the
    recogniser dropping the "don't" and sending "go left".  It also absorbs the start of
    talk that is not a command."""
    if not kinds or any(k not in _KINDS for k in kinds):
        raise ValueError(f"kinds must be a non-empty subset of {_KINDS}")
    g = _vocabulary(known_words)
    lines = ["#JSGF V1.0;", "grammar lapcam;"]
    names = []
    for i, group in enumerate(g.direction_groups):
        if group:
            names.append(f"<dir{i}>")
            lines.append(f"<dir{i}> = {_alts(group)};")
    if g.away_idiom:
        names.append(f"({_alts(g.away_idiom)}) away")
    lines.append(f"<direction> = {_alts(names)};")
    lines.append(f"<lateral> = {_alts(g.lateral)};")
    lines.append(f"<lead> = {_alts(_LEAD)};")
    lines.append(f"<towards> = {_alts(_TOWARDS)};")
    lines.append(f"<move> = [<lead>] <direction> [{_alts(_DIR_TAIL)}]"
                 f" | [<lead>] <towards> <lateral> [{_alts(_DIR_TAIL)}];")
    lines.append(f"<halt> = [{_alts(_STOP_OPENERS)}] ({_alts(g.stop)}) [{_alts(_STOP_TAIL)}] [{_alts(_STOP_END)}];")
    lines.append(f"<resume> = ({_alts(g.resume)}) [{_alts(_RESUME_TAIL)}];")
    lines.append(f"<clean> = ({_alts(g.clean)}) [{_alts(_CLEAN_OBJECT)}] [{_alts(_CLEAN_TAIL)}];")
    neg = ""
    if g.negations:
        lines.append(f"<negation> = {_alts(g.negations)};")
        neg = "[<negation>] "
    body = " | ".join(f"[{_alts(_OPENERS)}] <{k}>" if k != "halt" else "<halt>" for k in kinds)
    lines.append(f"public <command> = {neg}({body});")
    return "\n".join(lines) + "\n"


def grammar_sentences(known_words: "set[str] | None" = None, negated: bool = False,
                      kinds: tuple[str, ...] = _KINDS) -> Iterator[str]:
    """Every sentence of ``build_grammar`` without (or, ``negated``, with) the leading negation."""
    g = _vocabulary(known_words)

    def opt(items):
        return ("",) + tuple(items)

    def join(*parts):
        return " ".join(p for p in parts if p)

    directions = [p for group in g.direction_groups for p in group] + [f"{w} away" for w in g.away_idiom]
    moves = [join(lead, d, tail) for lead in opt(_LEAD) for d in directions for tail in opt(_DIR_TAIL)]
    moves += [join(lead, t, lat, tail) for lead in opt(_LEAD) for t in _TOWARDS for lat in g.lateral
              for tail in opt(_DIR_TAIL)]
    halts = [join(o, s, t, e) for o in opt(_STOP_OPENERS) for s in g.stop for t in opt(_STOP_TAIL)
             for e in opt(_STOP_END)]
    resumes = [join(r, t) for r in g.resume for t in opt(_RESUME_TAIL)]
    cleans = [join(c, o, t) for c in g.clean for o in opt(_CLEAN_OBJECT) for t in opt(_CLEAN_TAIL)]
    prefixes = g.negations if negated else ("",)
    bodies = {"move": moves, "resume": resumes, "clean": cleans}
    for neg in prefixes:
        for k in kinds:
            if k == "halt":
                for body in halts:
                    yield join(neg, body)
                continue
            for opener, body in itertools.product(opt(_OPENERS), bodies[k]):
                yield join(neg, opener, body)


def grammar_words() -> set[str]:
    """Every word the grammar may use (before pronunciation checks)."""
    g = _vocabulary()
    words: set[str] = {"away"}
    for group in (*g.direction_groups, g.away_idiom, g.lateral, g.stop, g.resume, g.clean, g.negations, _LEAD,
                  _TOWARDS, _OPENERS, _STOP_OPENERS, _STOP_TAIL, _STOP_END, _RESUME_TAIL, _CLEAN_OBJECT,
                  _CLEAN_TAIL, _DIR_TAIL):
        for phrase in group:
            words.update(phrase.split())
    return words


# --------------------------------------------------------------------------- audio helpers

def to_float_mono(pcm) -> np.ndarray:
    """int16 (or other integer) PCM or float in [-1, 1] -> float64 on the int16 scale.

    2-D input is (samples, channels) and is averaged.  Raises ValueError on anything
    else (wrong dtype, 3-D, non-finite samples)."""
    a = np.asarray(pcm)
    if a.ndim not in (1, 2):
        raise ValueError(f"audio must be 1-D (or samples x channels), got shape {a.shape}")
    if a.dtype == np.int16:
        x = a.astype(np.float64)
    elif np.issubdtype(a.dtype, np.integer):
        x = a.astype(np.float64) * (32768.0 / (float(np.iinfo(a.dtype).max) + 1.0))
    elif np.issubdtype(a.dtype, np.floating):
        x = a.astype(np.float64)
        if not np.all(np.isfinite(x)):
            raise ValueError("audio contains NaN or inf")
        x *= 32768.0
    else:
        raise ValueError(f"unsupported audio dtype {a.dtype}")
    return x.mean(axis=1) if x.ndim == 2 else x


def resample(x: np.ndarray, rate_in: int, rate_out: int = MODEL_RATE) -> np.ndarray:
    """Polyphase resampling (scipy), exact for any integer rates."""
    if rate_in == rate_out or len(x) == 0:
        return x
    from scipy.signal import resample_poly
    g = gcd(int(rate_in), int(rate_out))
    return resample_poly(x, rate_out // g, rate_in // g)


def _frame_db(x: np.ndarray, n: int) -> np.ndarray:
    """Energy of consecutive n-sample frames in dB re 1 (int16 scale: 90.3 dB = full scale)."""
    m = len(x) // n
    if m == 0:
        return np.full(1, 10 * math.log10(np.mean(x ** 2) + 1e-3)) if len(x) else np.zeros(0)
    return 10 * np.log10(np.mean(x[:m * n].reshape(m, n) ** 2, axis=1) + 1e-3)


_FULL_SCALE_DB = 20 * math.log10(32768.0)


def _pink(n: int, rng: np.random.Generator) -> np.ndarray:
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.arange(len(spec), dtype=np.float64)
    f[0] = 1.0
    y = np.fft.irfft(spec / np.sqrt(f), n)
    return y / (np.std(y) + 1e-12)


# --------------------------------------------------------------------------- recogniser

@dataclass(frozen=True)
class AsrParams:
    min_confidence: float = 0.5       # a motion, resume or cleaning below this -> rejected (empty text)
    min_stop_confidence: float = 0.3  # a stop needs less: below this -> rejected
    # Asymmetric evidence (issue 9), tuned with bench_asr.py --tune (145/175 wpm, other variants)
    # to no stop heard as another command there: see decide().
    stop_margin: float = 1.0          # best sentence beats the best stop by less (per frame) -> stop
    other_margin: float = 6.5         # ... by less than this -> rejected: a stop is plausible
    stop_plausible_confidence: float = 0.5  # the best stop sentence alone this confident -> rejected
    gap_at_half: float = 18.0         # score gap (phone loop - grammar) per frame where confidence = 0.5
    gap_scale: float = 1.0            # width of the logistic (score units per frame)
    gap_context_frames: int = 60      # added to the frame count: the gap is not judged on a few frames
    min_speech_dbfs: float = -50.0    # loudest 10 ms frame quieter than this -> silence
    speech_over_floor_db: float = 8.0   # a frame is speech this far above the noise floor ...
    speech_below_peak_db: float = 30.0  # ... and no further than this below the loudest frame
    min_speech_s: float = 0.12        # less speech than this -> rejected
    max_utterance_s: float = 4.0      # longer (after trimming) -> rejected: commands are short
    margin_s: float = 0.25            # context kept before / after the speech
    target_rms: float = 3000.0        # speech level after scaling (int16 scale)
    noise_floor_snr_db: float = 20.0  # top the floor up to this far below the speech (pink noise)
    seed: int = 1                     # noise seed: the same input gives the same result
    wip: float = 0.2                  # pocketsphinx word insertion penalty (tuned, default 0.65)
    stop_beam: float = 1e-80          # beams of the stop-only pass (pocketsphinx default 1e-48)
    model_dir: str = ""               # acoustic model; "" = pocketsphinx's bundled en-us
    dictionary: str = ""              # pronunciation dictionary; "" = the bundled cmudict-en-us

    def __post_init__(self) -> None:
        if self.gap_context_frames < 0:
            raise ValueError("gap_context_frames must be >= 0")
        for name in ("gap_scale", "min_speech_s", "max_utterance_s", "target_rms", "wip"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v}")
        if not self.stop_margin <= self.other_margin:
            raise ValueError("stop_margin must be <= other_margin")
        if not 0.0 < self.stop_beam < 1.0:
            raise ValueError("stop_beam must be in (0, 1)")
        for name in ("min_stop_confidence", "stop_plausible_confidence"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]")
        for name in ("min_confidence", "min_stop_confidence", "stop_plausible_confidence", "stop_margin",
                     "other_margin", "gap_at_half",
                     "min_speech_dbfs", "speech_over_floor_db",
                     "speech_below_peak_db", "margin_s", "noise_floor_snr_db"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError("min_confidence must be in [0, 1]")
        if self.margin_s < 0:
            raise ValueError("margin_s must be >= 0")


class Recognition(NamedTuple):
    text: str            # "" = rejected (silence, no match, low confidence)
    confidence: float    # 0..1
    latency_ms: float    # wall time of the whole call


@dataclass(frozen=True)
class RecognitionDetail:
    text: str
    confidence: float
    latency_ms: float
    hypothesis: str = ""      # the grammar's best sentence, also when rejected
    reason: str = ""          # why rejected ("" when accepted)
    speech_s: float = 0.0     # duration decoded (after trimming)
    gap: float = float("nan")  # per-frame score gap behind the confidence
    stop_hypothesis: str = ""  # the best stop sentence (second pass; = hypothesis when that is a stop)
    stop_gap: float = float("nan")  # its per-frame gap to the phone loop
    margin: float = float("nan")    # per frame, best sentence minus best stop (0 when the best is a stop)

    def as_tuple(self) -> Recognition:
        return Recognition(self.text, self.confidence, self.latency_ms)


def _confidence(gap: float, p: AsrParams) -> float:
    z = (gap - p.gap_at_half) / p.gap_scale
    return 1.0 / (1.0 + math.exp(min(max(z, -60.0), 60.0)))


def is_stop(text: str) -> bool:
    """Whether the parser makes ``text`` a stop (the same rule as typed text)."""
    r = vc.parse_command(text)
    return isinstance(r, vc.VoiceCommand) and r.kind == "stop"


def decide(hypothesis: str, gap: float, stop_hypothesis: str, stop_gap: float,
           p: AsrParams) -> tuple[str, float, str, float]:
    """Asymmetric evidence: (text, confidence, reason, margin) from the two passes' results.

    Why: a stop heard as a motion or a cleaning is the worst mistake of the audio path (a
    missed stop that also moves), a motion heard as a stop only holds the arm.  So a stop
    is accepted on the first pass's word at a low confidence (``min_stop_confidence``);
    anything else must also beat the best stop sentence of the stop-only pass by
    ``other_margin`` per frame (when it beats it by less than ``stop_margin`` the stop is
    taken instead, between the two the utterance is rejected), the stop sentence must not
    be plausible on its own (confidence below ``stop_plausible_confidence``), and the
    sentence must reach ``min_confidence``.  Gaps are per frame (see the module docstring);
    ``stop_gap`` is inf when the stop pass found no sentence.  Pure, so that the benchmark
    can replay thresholds on recorded scores."""
    if is_stop(hypothesis):
        conf = _confidence(gap, p)
        if conf < p.min_stop_confidence:
            return "", conf, f"low confidence {conf:.2f} (stop)", 0.0
        return hypothesis, conf, "", 0.0
    margin = stop_gap - gap if stop_hypothesis else float("inf")
    if margin < p.stop_margin:
        conf = _confidence(stop_gap, p)
        if conf < p.min_stop_confidence:
            return "", conf, f"low confidence {conf:.2f} (stop within {margin:.2f} of {hypothesis!r})", margin
        return stop_hypothesis, conf, "", margin
    conf = _confidence(gap, p)
    if margin < p.other_margin:
        return "", conf, f"a stop is plausible ({stop_hypothesis!r} within {margin:.2f} of {hypothesis!r})", margin
    stop_conf = _confidence(stop_gap, p)
    if stop_conf >= p.stop_plausible_confidence:
        return "", conf, f"a stop is plausible ({stop_hypothesis!r} at confidence {stop_conf:.2f})", margin
    if conf < p.min_confidence:
        return "", conf, f"low confidence {conf:.2f}", margin
    return hypothesis, conf, "", margin


def _missing_pron(word: str, lookup) -> str | None:
    """A pronunciation for a vocabulary word the dictionary lacks, derived from a sibling."""
    if word.endswith("nt") and lookup(word[:-1] + "'t"):          # dont -> don't
        return lookup(word[:-1] + "'t")
    if word.endswith("s") and lookup(word[:-1]):                   # leftwards -> leftward + Z
        return lookup(word[:-1]) + " Z"
    return None


class CommandRecognizer:
    """pocketsphinx with the command grammar and a phone-loop confidence (fully offline)."""

    def __init__(self, params: AsrParams | None = None):
        import pocketsphinx  # optional dependency: imported only when the audio path is used

        self.params = p = params or AsrParams()
        base = pocketsphinx.get_model_path()
        hmm = p.model_dir or os.path.join(base, "en-us", "en-us")
        dic = p.dictionary or os.path.join(base, "en-us", "cmudict-en-us.dict")
        config = pocketsphinx.Config(hmm=hmm, dict=dic, lm=None, loglevel="FATAL")
        config["bestpath"] = False
        config["wip"] = p.wip
        config["samprate"] = float(MODEL_RATE)
        self._ps = pocketsphinx
        self._decoder = pocketsphinx.Decoder(config)          # first pass: the whole grammar
        # One decoder per search: pocketsphinx 5 carries state from one search into the next
        # in one decoder (the stop grammar found no sentence at all after the phone loop had
        # run on the same audio, and "now pause" when it ran first).
        stop_config = pocketsphinx.Config(hmm=hmm, dict=dic, lm=None, loglevel="FATAL")
        for k in ("bestpath", "wip", "samprate"):
            stop_config[k] = config[k]
        stop_config["beam"] = p.stop_beam      # a small grammar: a wide beam is cheap and finds its best
        stop_config["wbeam"] = p.stop_beam
        stop_config["pbeam"] = p.stop_beam
        self._stop_decoder = pocketsphinx.Decoder(stop_config)
        self._phone_decoder = pocketsphinx.Decoder(config)
        self._logmath = self._decoder.get_logmath()
        self.added_pronunciations: dict[str, str] = {}
        self.skipped_words: list[str] = []
        known = set()
        for w in sorted(grammar_words()):
            if self._decoder.lookup_word(w) is not None:
                known.add(w)
                continue
            pron = _missing_pron(w, self._decoder.lookup_word)
            if pron is None:
                self.skipped_words.append(w)
                continue
            for d in (self._decoder, self._stop_decoder, self._phone_decoder):
                d.add_word(w, pron, False)
            self.added_pronunciations[w] = pron
            known.add(w)
        self.grammar = build_grammar(known)
        self.known_words = frozenset(known)
        self._decoder.add_jsgf_string("commands", self.grammar)
        self.stop_grammar = build_grammar(known, kinds=("halt",))
        self._stop_decoder.add_jsgf_string("stops", self.stop_grammar)
        self._stop_decoder.activate_search("stops")
        self._phone_decoder.add_allphone_file("phones", None)   # uniform phone loop: the confidence reference
        self._phone_decoder.activate_search("phones")
        self._decoder.activate_search("commands")
        self._decoders = {"commands": self._decoder, "stops": self._stop_decoder, "phones": self._phone_decoder}
        self._lock = threading.Lock()
        # warm up (imports scipy.signal, first decode of each search), not the first command's problem
        warm = _pink(MODEL_RATE // 2, np.random.default_rng(0)) * 300
        resample(warm, 2 * MODEL_RATE)
        for search in ("commands", "stops", "phones"):
            self._decode(warm.astype(np.int16), search)

    # ---------------------------------------------------------------- public API
    def recognize(self, pcm, sample_rate: int) -> Recognition:
        """(text, confidence, latency_ms); text "" when rejected.  Never raises on bad audio."""
        return self.recognize_detailed(pcm, sample_rate).as_tuple()

    def recognize_detailed(self, pcm, sample_rate: int) -> RecognitionDetail:
        t0 = time.perf_counter()

        def done(**kw) -> RecognitionDetail:
            kw.setdefault("text", "")
            kw.setdefault("confidence", 0.0)
            return RecognitionDetail(latency_ms=(time.perf_counter() - t0) * 1e3, **kw)

        try:
            rate = int(sample_rate)
            if rate != sample_rate or not 4000 <= rate <= 192000:
                return done(reason=f"unsupported sample rate {sample_rate!r}")
            x = to_float_mono(pcm)
        except (TypeError, ValueError) as exc:
            return done(reason=f"bad audio: {exc}")
        if len(x) == 0:
            return done(reason="empty audio")
        x = resample(x, rate)
        seg, why = self._endpoint(x)
        if seg is None:
            return done(reason=why)
        speech_s = len(seg) / MODEL_RATE
        if speech_s > self.params.max_utterance_s:
            return done(reason=f"too long for a command ({speech_s:.1f} s > {self.params.max_utterance_s:.1f} s)",
                        speech_s=speech_s)
        audio = self._condition(seg)
        with self._lock:
            hyp, score, n = self._decode(audio, "commands")
            if not hyp:
                return done(reason="no grammar sentence matches", speech_s=speech_s)
            _, ref, _ = self._decode(audio, "phones")
            norm = max(n + self.params.gap_context_frames, 1)
            gap = (ref - score) / norm
            if is_stop(hyp):
                stop_hyp, stop_gap = hyp, gap
            else:   # second pass: the best stop sentence, and how far behind it is
                stop_hyp, stop_score, _ = self._decode(audio, "stops")
                stop_gap = (ref - stop_score) / norm if stop_hyp else float("inf")
        text, conf, reason, margin = decide(hyp, gap, stop_hyp, stop_gap, self.params)
        return done(text=text, confidence=conf, hypothesis=hyp, reason=reason, speech_s=speech_s, gap=gap,
                    stop_hypothesis=stop_hyp, stop_gap=stop_gap, margin=margin)

    # ---------------------------------------------------------------- steps
    def _endpoint(self, x: np.ndarray) -> tuple[np.ndarray | None, str]:
        p = self.params
        n = MODEL_RATE // 100
        e = _frame_db(x, n)
        peak = float(e.max())
        if peak - _FULL_SCALE_DB < p.min_speech_dbfs:
            return None, f"silence (loudest frame {peak - _FULL_SCALE_DB:.0f} dBFS)"
        floor = float(np.percentile(e, 10))
        thr = max(floor + p.speech_over_floor_db, peak - p.speech_below_peak_db)
        on = np.nonzero(e > thr)[0]
        if len(on) * n / MODEL_RATE < p.min_speech_s:
            return None, f"no speech ({len(on) * 10} ms above the noise floor)"
        m = int(p.margin_s * MODEL_RATE)
        a = max(0, on[0] * n - m)
        b = min(len(x), (on[-1] + 1) * n + m)
        return x[a:b], ""

    def _condition(self, x: np.ndarray) -> np.ndarray:
        p = self.params
        e = _frame_db(x, MODEL_RATE // 100)
        speech_p = 10 ** (np.percentile(e, 90) / 10)
        noise_p = 10 ** (np.percentile(e, 10) / 10)
        g = p.target_rms / math.sqrt(speech_p)
        y = x * g
        want = p.target_rms ** 2 / 10 ** (p.noise_floor_snr_db / 10)
        have = noise_p * g * g
        if want > have:
            y = y + _pink(len(y), np.random.default_rng(p.seed)) * math.sqrt(want - have)
        return np.clip(np.round(y), -32768, 32767).astype(np.int16)

    def _decode(self, audio: np.ndarray, search: str) -> tuple[str, float, int]:
        d = self._decoders[search]
        try:
            d.start_utt()
        except RuntimeError:   # an earlier call was interrupted mid-utterance (a timeout, Ctrl-C)
            d.end_utt()
            d.start_utt()
        try:
            d.process_raw(audio.tobytes(), False, True)
        finally:
            d.end_utt()
        h = d.hyp()
        if h is None or not h.hypstr.strip():
            return "", float("-inf"), d.n_frames()
        score = self._logmath.log(h.score) if h.score > 0 else -1e12
        return " ".join(h.hypstr.split()), float(score), d.n_frames()


# --------------------------------------------------------------------------- endpointing (streams)

@dataclass(frozen=True)
class EndpointerParams:
    frame_s: float = 0.02            # analysis frame
    start_db: float = 10.0           # speech starts this far above the tracked noise floor ...
    min_start_dbfs: float = -55.0    # ... and above this absolute level
    start_frames: int = 3            # consecutive loud frames to start (60 ms)
    end_silence_s: float = 0.5       # this much quiet ends an utterance
    pre_roll_s: float = 0.25         # audio kept from before the start
    min_utterance_s: float = 0.15    # shorter bursts (clicks) are dropped
    max_utterance_s: float = 5.0     # longer: cut and emitted (the recogniser then rejects it)
    floor_init_dbfs: float = -70.0   # initial noise-floor estimate
    floor_rise_db_per_s: float = 3.0  # the floor follows a louder background this slowly

    def __post_init__(self) -> None:
        if not (0.005 <= self.frame_s <= 0.1):
            raise ValueError("frame_s must be in [0.005, 0.1]")
        if self.start_frames < 1 or self.end_silence_s <= 0 or self.max_utterance_s <= self.min_utterance_s:
            raise ValueError("bad endpointer timing parameters")


class EnergyEndpointer:
    """Cuts a stream of PCM chunks into utterances by frame energy (no rclpy).

    A frame is loud when it is ``start_db`` above the noise floor and above
    ``min_start_dbfs``.  The floor is tracked between utterances: it drops to any quieter
    frame at once (but not below ``min_start_dbfs - start_db``, so digital silence does
    not make a quiet room "loud") and rises slowly, so speech does not lift it; an
    utterance cut at ``max_utterance_s`` was most likely a louder background (suction,
    a fan), and the floor jumps to its 20th-percentile level.  ``start_frames`` loud
    frames in a row start an utterance (with ``pre_roll_s`` of audio before it);
    ``end_silence_s`` without a loud frame ends it; bursts whose speech part is shorter
    than ``min_utterance_s`` are dropped.  ``feed`` returns the finished utterances
    (float, int16 scale, at the stream's rate)."""

    def __init__(self, sample_rate: int, params: EndpointerParams | None = None):
        if int(sample_rate) != sample_rate or sample_rate < 4000:
            raise ValueError(f"bad sample rate {sample_rate!r}")
        self.rate = int(sample_rate)
        self.p = p = params or EndpointerParams()
        self.n = max(1, int(round(p.frame_s * self.rate)))
        self.floor_db = p.floor_init_dbfs + _FULL_SCALE_DB
        self._pending = np.zeros(0)
        self._pre: list[np.ndarray] = []
        self._pre_max = max(1, int(round(p.pre_roll_s / p.frame_s))) + p.start_frames
        self._utt: list[np.ndarray] = []
        self._energies: list[float] = []
        self._floor_min = p.min_start_dbfs - p.start_db + _FULL_SCALE_DB
        self._loud_run = 0
        self._first_loud = 0      # index in _utt of the first loud frame
        self._last_loud = 0       # index in _utt of the last loud frame
        self.in_speech = False

    def feed(self, chunk) -> list[np.ndarray]:
        x = to_float_mono(chunk)
        buf = np.concatenate([self._pending, x])
        m = len(buf) // self.n
        self._pending = buf[m * self.n:]
        out: list[np.ndarray] = []
        p = self.p
        rise = p.floor_rise_db_per_s * p.frame_s
        for i in range(m):
            f = buf[i * self.n:(i + 1) * self.n]
            e = 10 * math.log10(float(np.mean(f * f)) + 1e-3)
            loud = e > self.floor_db + p.start_db and e - _FULL_SCALE_DB > p.min_start_dbfs
            if not self.in_speech:
                self.floor_db = e if e < self.floor_db else self.floor_db + min(rise, e - self.floor_db)
                self.floor_db = max(self.floor_db, self._floor_min)
                self._pre.append(f)
                self._energies.append(e)
                if len(self._pre) > self._pre_max:
                    self._pre.pop(0)
                    self._energies.pop(0)
                self._loud_run = self._loud_run + 1 if loud else 0
                if self._loud_run >= p.start_frames:
                    self.in_speech = True
                    self._utt = self._pre
                    self._pre = []
                    self._first_loud = len(self._utt) - p.start_frames
                    self._last_loud = len(self._utt) - 1
                continue
            self._utt.append(f)
            self._energies.append(e)
            if loud:
                self._last_loud = len(self._utt) - 1
            quiet_s = (len(self._utt) - 1 - self._last_loud) * p.frame_s
            if quiet_s >= p.end_silence_s or len(self._utt) * p.frame_s >= p.max_utterance_s:
                if quiet_s < p.end_silence_s:   # cut at the maximum length: re-estimate the floor
                    self.floor_db = max(self.floor_db, float(np.percentile(self._energies, 20)))
                utt = self._finish()
                if utt is not None:
                    out.append(utt)
        return out

    def flush(self) -> list[np.ndarray]:
        """End of stream: the utterance in progress, if any."""
        if not self.in_speech:
            return []
        utt = self._finish()
        return [utt] if utt is not None else []

    def _finish(self) -> np.ndarray | None:
        speech_s = (self._last_loud - self._first_loud + 1) * self.p.frame_s
        utt = np.concatenate(self._utt) if self._utt else np.zeros(0)
        self._utt, self._energies, self.in_speech, self._loud_run = [], [], False, 0
        if speech_s < self.p.min_utterance_s:
            return None
        return utt

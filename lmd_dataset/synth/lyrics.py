"""LMD-Synth lyrics: lines on the bar grid, some calling for a gesture by one keyword.

Gesture keywords (one per line at most; ``keyword_of`` finds it; synonyms in
:data:`KEYWORD_FORMS` map to one class). The gesture the dancer performs for the whole line, and
what the detector in ``justlmd.lmd_dataset.core.gestures`` looks for (whole-body gestures move the legs
and the root too):

=========  ====================================================  ==============================================
keyword    gesture (held for the line's duration)                 detector (body frame: x left, y up, z fwd)
=========  ====================================================  ==============================================
up         both arms raised overhead, pumping on the beat         both wrists above the head
(high)
down       torso and hips bent forward, hands reaching to knees   shoulders sunk toward the pelvis, wrists low
clap       hands clap in front of the chest every other beat      wrists meet (within 0.3 s) in front of chest
wave       right arm raised, forearm waving side to side          one wrist well above the head, the other low
point      right arm extended forward at shoulder height          one wrist far forward at shoulder height
no         forearms crossed in an X in front of the chest,        wrists crossed over the midline in front of
           head shaking                                           the chest
fly        both arms spread wide like wings, flapping             both wrists far out to the sides
left       left arm extended out to the side, right arm down      left wrist far out, right wrist not
jump       jumps between the beats, both feet off the floor       both feet off the floor (within 0.4 s)
turn       full stepping spins, a quarter turn per step           the heading turns faster than 55-80 deg/s
(spin,
around)
drop       deep squat toward the floor, hands on the knees        the pelvis low over the floor
(floor)
step       high-knee steps travelling across the stage            each foot lifted high in turn (within 0.9 s)
(run,
walk)
shake      fast (~6 Hz) shimmy of the chest against the hips      fast shoulder-vs-hip twist (2nd difference)
stop       freeze, both hands pushed forward, palms out           both wrists far forward at shoulder height,
                                                                  apart
heart      both hands held on the heart (left chest)              both wrists at the left chest
(love)
back       step back, upper body leaning back                     shoulders behind the pelvis
right      right arm extended out to the side, left arm down      right wrist far out, left wrist not
=========  ====================================================  ==============================================

Exact thresholds: ``justlmd.lmd_dataset.core.gestures``.

Lines without a keyword use filler vocabulary that shares no word form with the keywords or
their synonyms (checked at import). Each vocal section (verse, chorus, bridge) gets one line per 1 or 2 bars;
the lines of a repeated chorus are reused from the first chorus only sometimes, so the same
music phrase carries different words (and gestures) across repeats.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numpy as np

# The vocabulary lives in core.keywords; these names stay importable from here (0.1 had them here).
from ..core.keywords import GESTURE_DESCRIPTIONS as GESTURE_DESCRIPTIONS
from ..core.keywords import KEYWORD_FORMS, KEYWORDS, lyric_words
from ..core.keywords import keyword_of as keyword_of
from .music import SongPlan

# Filler vocabulary (no keyword forms). Subjects carry whether the verb takes an -s.
# Keyword lines: templates with the keyword built in; {a} {b} are filled from short fillers.
KEYWORD_TEMPLATES: dict[str, tuple[str, ...]] = {
    "up": ("put your hands up {a}", "hands up {a}", "lift it up {b}", "we are going up {a}", "get up {b}",
           "up to the sky {a}", "hands up high {a}", "reach up {b}"),
    "down": ("get down {a}", "bring it down {b}", "get down low {a}", "going down {b}", "slow it down {a}",
             "all the way down {b}", "sit down {a}"),
    "clap": ("clap your hands {a}", "everybody clap {b}", "clap along {a}", "clap to the beat {b}",
             "make them clap {a}", "clap clap {b}", "we clap {a}"),
    "wave": ("wave your hand {a}", "wave to the crowd {b}", "say hello and wave {a}", "wave it {b}",
             "wave at me {a}", "wave goodbye {b}", "we wave {a}"),
    "point": ("point at the stars {a}", "point it out {b}", "I point at you {a}", "point the way {b}",
              "point to the light {a}", "point at me {b}", "point ahead {a}"),
    "no": ("no no no {a}", "I said no {b}", "oh no {a}", "no way {b}", "tell them no {a}",
           "no more {b}", "say no {a}"),
    "fly": ("spread your wings and fly {a}", "we can fly {b}", "fly away {a}", "let me fly {b}",
            "fly to the moon {a}", "like a bird we fly {b}", "fly with me {a}"),
    "left": ("to the left {a}", "over to the left {b}", "left side {a}", "look to the left {b}",
             "move it left {a}", "left hand out {b}", "to the left now {a}"),
    "jump": ("jump jump {a}", "everybody jump {b}", "jump to the beat {a}", "make me jump {b}",
             "we jumping {a}", "jump in the air {a}", "jump with me {b}"),
    "turn": ("turn around {a}", "spin me {b}", "turn it {a}", "spinning {b}", "we turn {a}",
             "spin spin spin {a}", "turn with me {b}"),
    "drop": ("drop it {a}", "drop it low {b}", "on the floor {a}", "hit the floor {a}", "drop to the beat {b}",
             "we drop {a}", "dropping {b}"),
    "step": ("step by step {a}", "run run run {b}", "walk with me {a}", "keep on running {b}",
             "step to the beat {a}", "we walk {b}", "step it {a}"),
    "shake": ("shake it {a}", "shake shake {b}", "shake your body {a}", "shake it off {b}",
              "we shake {a}", "shaking {b}", "shake it out {a}"),
    "stop": ("stop {a}", "stop it now", "don't stop {b}", "stop the music {a}",
             "we never stop {b}", "stop stop {a}", "make it stop {b}"),
    "heart": ("my heart {a}", "I love you {b}", "love me {a}", "in my heart {b}", "you got my heart {a}",
              "love is all {b}", "heart to heart {a}"),
    "back": ("come back {a}", "go back {b}", "bring it back {a}", "lean back {b}",
             "take me back {a}", "back to you {b}", "never look back {a}"),
    "right": ("to the right {a}", "over to the right {b}", "right side {a}", "look to the right {b}",
              "move it right {a}", "right hand out {b}", "to the right now {a}"),
}  # fmt: skip

SUBJECTS = (("we", False), ("you", False), ("I", False), ("they", False), ("everybody", True),
            ("baby", True), ("the city", True), ("my soul", True), ("the crowd", True))  # fmt: skip
# verb: (third person singular, gerund)
VERBS = {
    "dance": ("dances", "dancing"),
    "move": ("moves", "moving"),
    "shine": ("shines", "shining"),
    "sing": ("sings", "singing"),
    "feel": ("feels", "feeling"),
    "burn": ("burns", "burning"),
    "rise": ("rises", "rising"),
    "dream": ("dreams", "dreaming"),
    "glow": ("glows", "glowing"),
    "ride": ("rides", "riding"),
    "sway": ("sways", "swaying"),
    "groove": ("grooves", "grooving"),
    "bounce": ("bounces", "bouncing"),
    "glide": ("glides", "gliding"),
    "swing": ("swings", "swinging"),
    "smile": ("smiles", "smiling"),
    "float": ("floats", "floating"),
    "roll": ("rolls", "rolling"),
    "call": ("calls", "calling"),
    "stay": ("stays", "staying"),
}
_KEEP = {"keep": ("keeps", "keeping")}  # fmt: skip
PLACES = ("tonight", "all night", "in the light", "on the stage", "with me", "forever", "in the city",
          "to the rhythm", "to the music", "in the summer", "with the beat", "like a star", "again",
          "in the dark", "till the morning", "so bright", "together", "just now", "for you",
          "in the rain", "like fire", "on the radio", "all the time", "in my mind")  # fmt: skip
SHORT_FILL = ("tonight", "now", "yeah", "oh", "baby", "again", "with me", "all night", "for you",
              "just now", "together", "so fine", "hey", "oh oh", "")  # fmt: skip
# {v}/{v2}: verbs agreeing with {s}; {g}: a gerund; {b}: a bare verb.
FILLER_TEMPLATES = (
    "{s} {v} {p}",
    "{s} {v} and {v2} {p}",
    "oh {s} {v} {p}",
    "{s} {v} {p} {f}",
    "let it {b} {p}",
    "can you feel it {p}",
    "{s} {k} on {g}",
    "{p} {s} {v}",
    "we keep {g} {p}",
    "{g} {p}",
)


def _check_vocabulary() -> None:
    filler = set()
    items = [s for s, _ in SUBJECTS] + list(PLACES) + list(SHORT_FILL) + list(FILLER_TEMPLATES)
    items += [w for verb, forms in VERBS.items() for w in (verb, *forms)]
    for item in items:
        filler.update(lyric_words(item.replace("{", " ").replace("}", " ")))
    clash = filler & set(KEYWORD_FORMS)
    if clash:
        raise RuntimeError(f"LMD-Synth filler vocabulary contains keyword forms: {sorted(clash)}")
    for kw, templates in KEYWORD_TEMPLATES.items():
        for t in templates:
            found = {KEYWORD_FORMS[w] for w in lyric_words(t) if w in KEYWORD_FORMS}
            if found != {kw}:
                raise RuntimeError(f"template {t!r} must contain exactly the keyword {kw!r}, has {found}")


_check_vocabulary()


@dataclass
class SynthLine:
    """One lyric line: text, [start, end) seconds on the audio clock, the gesture it calls for."""

    text: str
    start: float
    end: float
    gesture: str | None
    section: str
    bar: int
    num_bars: int

    def to_dict(self) -> dict:
        return asdict(self)


def filler_line(rng: np.random.Generator) -> str:
    """A line with no gesture keyword."""
    t = str(rng.choice(FILLER_TEMPLATES))
    verbs = sorted(VERBS)
    v, v2 = (verbs[int(i)] for i in rng.choice(len(verbs), size=2, replace=False))
    subj, singular = SUBJECTS[int(rng.integers(len(SUBJECTS)))]

    def agree(verb: str) -> str:
        return {**VERBS, **_KEEP}[verb][0] if singular else verb

    text = t.format(
        s=subj,
        k=agree("keep"),
        v=agree(v),
        v2=agree(v2),
        b=v,
        g=VERBS[v][1],
        p=rng.choice(PLACES),
        f=rng.choice(SHORT_FILL),
    )
    return re.sub(r"\s+", " ", text).strip()


def keyword_line(keyword: str, rng: np.random.Generator) -> str:
    """A line built around ``keyword`` (one of :data:`KEYWORDS`)."""
    t = str(rng.choice(KEYWORD_TEMPLATES[keyword]))
    text = t.format(a=rng.choice(SHORT_FILL), b=rng.choice(PLACES))
    return re.sub(r"\s+", " ", text).strip()


def _line_text(rng: np.random.Generator, keyword_rate: float, last: str | None) -> tuple[str, str | None]:
    if rng.random() < keyword_rate:
        # Avoid the same gesture twice in a row: gestures then change at line boundaries.
        choices = [k for k in KEYWORDS if k != last]
        kw = str(rng.choice(choices))
        return keyword_line(kw, rng), kw
    return filler_line(rng), None


def write_lyrics(plan: SongPlan, rng: np.random.Generator, keyword_rate: float = 0.6) -> list[SynthLine]:
    """Lyric lines for every vocal section of ``plan``, on its bar grid.

    A section's lines span 2 bars when a bar is shorter than 2.2 s (fast songs) and 1 bar
    otherwise, with a few 2-bar lines mixed into slow songs; lines tile the section with no gap.
    The first chorus's lines are kept for later choruses with probability 0.5 each (the music
    repeats, the words sometimes do not), and at least one line of every repeat differs.
    """
    if not 0.0 <= keyword_rate <= 1.0:
        raise ValueError(f"keyword_rate must be within [0, 1], got {keyword_rate}")
    bar_s = plan.seconds_per_bar
    lines: list[SynthLine] = []
    first_chorus: list[tuple[str, str | None, int, int]] | None = None
    last_kw: str | None = None
    for sec in plan.sections:
        if sec.name not in ("verse", "chorus", "bridge"):
            continue
        if sec.name == "chorus" and first_chorus is not None:
            slots = []
            changed = False
            # A shorter chorus repeats the start of the first one.
            template = [
                (t, g, r, min(n, sec.num_bars - r)) for t, g, r, n in first_chorus if r < sec.num_bars
            ]
            for k, (text, kw, rel, nb) in enumerate(template):
                force = not changed and k == len(template) - 1
                if force or rng.random() < 0.5:
                    text, kw = _line_text(rng, keyword_rate, last_kw)
                    changed = True
                slots.append((text, kw, rel, nb))
                last_kw = kw
        else:
            slots = []
            rel = 0
            while rel < sec.num_bars:
                nb = 2 if bar_s < 2.2 else (2 if rng.random() < 0.2 else 1)
                nb = min(nb, sec.num_bars - rel)
                text, kw = _line_text(rng, keyword_rate, last_kw)
                slots.append((text, kw, rel, nb))
                last_kw = kw
                rel += nb
            if sec.name == "chorus":
                first_chorus = list(slots)
        for text, kw, rel, nb in slots:
            bar = sec.start_bar + rel
            lines.append(
                SynthLine(
                    text=text,
                    start=round(plan.bar_time(bar), 3),
                    end=round(plan.bar_time(bar + nb), 3),
                    gesture=kw,
                    section=sec.name,
                    bar=bar,
                    num_bars=nb,
                )
            )
    return lines

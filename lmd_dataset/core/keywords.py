"""The gesture keywords lyrics can call for: the 17 classes, the word forms that count as each, what
each gesture looks like, and :func:`keyword_of` (a lyric line -> its keyword).

One vocabulary for the whole toolkit: LMD-Synth writes its lyrics and dances from it, the
detectors in :mod:`justlmd.lmd_dataset.core.gestures` score it, and training, evaluation and the
benchmarks report the lyric-gesture accuracy (:func:`justlmd.lmd_dataset.core.metrics.lyric_gesture_accuracy`) over it.
"""

from __future__ import annotations

import re

#: The gesture keywords, in a fixed order (class index = position): the original eight first,
#: then the whole-body actions real lyrics sing most (issue 13's count over 92 JustLMD LRCs).
KEYWORDS: tuple[str, ...] = (
    "up", "down", "clap", "wave", "point", "no", "fly", "left",
    "jump", "turn", "drop", "step", "shake", "stop", "heart", "back", "right",
)  # fmt: skip

#: Word forms that count as each keyword in ``keyword_of`` (synonyms map to one gesture class).
KEYWORD_FORMS: dict[str, str] = {
    "up": "up", "high": "up", "higher": "up",
    "down": "down",
    "clap": "clap", "claps": "clap", "clapping": "clap",
    "wave": "wave", "waves": "wave", "waving": "wave",
    "point": "point", "points": "point", "pointing": "point",
    "no": "no",
    "fly": "fly", "flies": "fly", "flying": "fly",
    "left": "left",
    "jump": "jump", "jumps": "jump", "jumping": "jump",
    "turn": "turn", "turns": "turn", "turning": "turn", "spin": "turn", "spins": "turn",
    "spinning": "turn", "around": "turn",
    "drop": "drop", "drops": "drop", "dropping": "drop", "floor": "drop",
    "step": "step", "steps": "step", "stepping": "step", "run": "step", "runs": "step",
    "running": "step", "walk": "step", "walks": "step", "walking": "step",
    "shake": "shake", "shakes": "shake", "shaking": "shake",
    "stop": "stop", "stops": "stop", "stopping": "stop",
    "heart": "heart", "hearts": "heart", "love": "heart", "loves": "heart", "loving": "heart",
    "back": "back",
    "right": "right",
}  # fmt: skip

GESTURE_DESCRIPTIONS: dict[str, str] = {
    "up": "both arms raised overhead, pumping on the beat",
    "down": "torso bent forward, both hands reaching down to the knees",
    "clap": "hands clapping in front of the chest on every other beat",
    "wave": "right arm raised, forearm waving side to side",
    "point": "right arm extended forward at shoulder height",
    "no": "forearms crossed in an X in front of the chest, head shaking",
    "fly": "both arms spread wide to the sides like wings, flapping",
    "left": "left arm extended out to the side, right arm down",
    "jump": "jumps with both feet off the floor between the beats, landing into the knee bend on the beat",
    "turn": "full stepping spins on the spot, a quarter turn per step (every beat; every other above 125 BPM)",
    "drop": "a deep squat toward the floor, hands forward, bouncing on the beat",
    "step": "high-knee steps travelling across the stage, one foot up per step, arms swinging",
    "shake": "a fast shimmy of the shoulders and hips",
    "stop": "freeze with both hands pushed forward, palms out",
    "heart": "both hands held on the heart (left chest), pulsing on the beat",
    "back": "a step back, leaning the upper body back, arms low",
    "right": "right arm extended out to the side, left arm down",
}

_WORD_RE = re.compile(r"[a-z']+")


def lyric_words(text: str) -> list[str]:
    """The lower-case words of ``text`` (letters and apostrophes), as keyword matching sees them."""
    return _WORD_RE.findall(text.lower())


def keyword_of(text: str) -> str | None:
    """The gesture keyword of a lyric line (the first keyword form in it), or None.

    Matching is on whole words, case-insensitive, with the forms in :data:`KEYWORD_FORMS`
    (``"Clapping!"`` -> ``"clap"``).
    """
    for w in lyric_words(text):
        if w in KEYWORD_FORMS:
            return KEYWORD_FORMS[w]
    return None

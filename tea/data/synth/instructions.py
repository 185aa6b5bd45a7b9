"""Spoken-style instructions (as in A2A) and the true subtask list behind them.

Each FORWARD leg is one subtask that ends at a landmark; every leg after the first starts with a turn.
Landmarks are always "the <colour> <noun>"; turns always say "left" or "right". A self-correction only
ever corrects a turn direction and always has the form "<wrong>... no wait, sorry, I mean <right>", so a
reader that takes the last direction word of a clause gets it right.
"""

from __future__ import annotations

import numpy as np

from .vocab import GROUND_PHRASES, INSTRUCTION_PHRASES, PLURAL_NOUNS

# clause templates and fillers (vocab.json)
_OPENERS, _FIRST, _NEXT, _STOP, _ASIDES, _CLOSERS = (INSTRUCTION_PHRASES[k] for k in
                                                     ("openers", "first", "next", "stop", "asides", "closers"))


def _be(noun: str) -> str:
    return "are" if noun in PLURAL_NOUNS else "is"


def make_instruction(rng: np.random.Generator, landmarks, turns, ground: str) -> tuple[str, list[dict]]:
    """Instruction text and the subtask list (step, subtask, start_condition, end_condition)."""
    g = str(rng.choice(GROUND_PHRASES[ground]))
    n = len(landmarks)
    clauses = []
    subtasks = []
    corrected = False
    for i, lm in enumerate(landmarks):
        phrase = lm.phrase
        if i == 0:
            text = str(rng.choice(_FIRST)).format(g=g, lm=phrase)
            sub = f"Move forward along {g} to {phrase}"
            start = "always"
        else:
            d = turns[i - 1][0]
            shown = d
            if not corrected and rng.random() < 0.15:
                wrong = "right" if d == "left" else "left"
                shown = f"{wrong}... no wait, sorry, I mean {d}"
                corrected = True
            text = str(rng.choice(_NEXT)).format(d=shown, prev=landmarks[i - 1].phrase, lm=phrase, g=g)
            sub = f"Turn {d} and move forward to {phrase}"
            start = f"{landmarks[i - 1].phrase} {_be(landmarks[i - 1].noun)} reached"
        if i == n - 1:
            text += str(rng.choice(_STOP))
            end = f"Stop when {phrase} {_be(lm.noun)} right in front of you"
        else:
            end = f"{phrase} {_be(lm.noun)} reached"
        if rng.random() < 0.2:
            text += f", {rng.choice(_ASIDES)}"
        clauses.append(text)
        subtasks.append({"step": i + 1, "subtask": sub, "start_condition": start, "end_condition": end})
    body = clauses[0]
    for c in clauses[1:]:
        body += str(rng.choice([", ", ". ", ", and "])) + c
    opener = str(rng.choice(_OPENERS))
    text = opener + (body[0].upper() + body[1:] if not opener or opener.endswith((". ", "! ")) else body) + "."
    text += str(rng.choice(_CLOSERS))
    # capitalise sentence starts after ". "
    parts = text.split(". ")
    text = ". ".join(p[:1].upper() + p[1:] for p in parts)
    return text, subtasks

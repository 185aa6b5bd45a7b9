"""``heuristic``: a rule-based STAND-IN for the three model roles. Not a model; results it gives are labelled so.

It reads only the messages (prompt text and image pixels, never simulator ground truth), answers in each role's
exact tag format, and is stateless. It lets the pipeline run with no weights and no network, as a realistic,
imperfect agent whose errors are the kind TEA can fix. The role comes from the system message (``detect_role``);
only the messages before the first assistant message are read, so a repair turn gets an answer to the original task.

Planner (text only): split the instruction into clauses (sentence ends, "then", "after that", ", and", ...); apply
self-corrections ("no wait", "sorry", "I mean", ...: a colour, noun, direction, number or whole clause replaces
the corrected one); drop clauses with no movement verb, first-person asides, verbless comma tails and "uh"/"um";
merge a bare final "stop" into the previous subtask (a middle "stop at X" becomes "walk up to X"). End conditions:
the "until ..." text, else "you are next to the <landmark>", else "the turn ... is complete"; the last one is
"Stop when ...". Fewer than 2 clauses -> approach + stop at the landmark.

Decision-maker (current subtask = first one not done): the target "<colour> <noun>" is the largest blob of pixels
nearest that palette colour in Lab (lightness down-weighted). A move subtask is done when the target is reached
(area >= reach_area x the noun's ``size_prior``, or bottom >= reach_bottom; merely visible for "see"/"spot"), and
rotates toward it when off-centre by more than rotate_tol (centre_tol for face/toward); without a target it ends
when the next subtask's target appears, else when the ground ahead stops looking open. A turn subtask rotates
until its own (else the next) target is centred within centre_tol, else until the ground ahead looks open; "at the
X" names where to turn, not what to face; "turn left and go to the X" follows the move rule once X is centred.
Rethink (a second image, the traversability map): tints are decoded against the camera image; in the alarming
zone a FORWARD with non-traversable share > block_frac finishes a near target's subtask or rotates toward the
more traversable side; a STOP with the zone clear and the target not firmly reached becomes FORWARD.

Classifier: each segment's mask is recovered from O_i - I (ignoring the number box); its region class (sky,
object, water, tall structure, then ground by majority colour: paved road, dirt, meadow, dense crops, sparse
plants) is traversable as ``_ROBOT_KINDS`` lists for the robot identity (an empty one: paved road and dirt only).

``noise`` > 0 perturbs answers with a generator seeded by the conversation digest (still deterministic) and by
``generation.seed`` when a request carries one (each seed is another sample): the decision-maker swaps its action,
the classifier flips each segment, with probability ``noise``; the planner has no noise. Token counts are rough
word counts (images count zero).
"""

from __future__ import annotations

import itertools
import json
import re
import time
from dataclasses import dataclass, field
from typing import Annotated

import annotated_types as at
import numpy as np

from tea.core.geometry import B_Z, H_Z, T_Z, zone_fraction, zone_mask
from tea.core.params import BYTE, NONNEG, POS, RATIO, UNIT, cache_key
from tea.core.types import FORWARD, LEFT, RIGHT, STOP
from tea.data.synth.vocab import LANDMARK_NOUNS
from tea.vlm.base import BaseChatModel, ChatReply, GenerationConfig, Message, as_array, is_image, messages_digest
from tea.vlm.standins import heuristic_vision as hv

ACTIONS = (FORWARD, LEFT, RIGHT, STOP)

# Colour words the planner knows (the decider can only see palette colours).
_EXTRA_COLOURS = ("white", "green", "brown", "black", "grey", "gray", "golden", "silver")

_STOPWORDS = set(
    """and then on in at near by to with until till of you there here is are which that where when after before
    for from so but or the a an it its your left right ahead again over under behind beside next past along
    toward towards into onto up down straight forward please now first stop one around side just as if
    walk go head move turn keep follow continue reach approach face""".split()
)

_MOVE_RE = re.compile(
    r"\b(?:walk(?:s|ing|ed)?|go(?:es|ing)?|head(?:s|ing)?|mov(?:e|es|ing)|turn(?:s|ing|ed)?|rotat(?:e|es|ing)|"
    r"stop(?:s|ping)?|continu(?:e|es|ing)|keep(?:s|ing)?|follow(?:s|ing)?|proceed(?:s|ing)?|cross(?:es|ing)?|"
    r"pass(?:es|ing)?|approach(?:es|ing)?|reach(?:es|ing)?|fac(?:e|es|ing)|advanc(?:e|es|ing)|steps?|"
    r"navigat(?:e|ing)|veer|bear|travel|enter|exit|leave|come|get to|make your way|make\s+an?\s+(?:left|right))\b",
    re.I,
)
_TURN_RE = re.compile(
    r"\b(?:turn(?:s|ing)?|rotat(?:e|es|ing)|veer|bear|fac(?:e|ing)|make\s+an?)\b[^.;]*?\b(left|right|around)\b", re.I
)
_STRONG_FIX = (
    r"no,?\s+wait|wait,?\s+no|no\s+no|sorry|oops|i\s+mean|i\s+meant|scratch\s+that|correction|my\s+bad|"
    r"my\s+mistake|rather"
)
_FIX_RE = re.compile(rf"(?:\b(?:{_STRONG_FIX})\b|(?:(?<=[,;—–-])|^)\s*no\s*[,!]|\bactually\b)[,:!]?", re.I)
_FILLER_RE = re.compile(
    r"^\s*(?:(?:hi|hello|hey|greetings|good\s+(?:morning|afternoon|evening))(?:\s+there)?"
    r"(?:\s+(?:robot|buddy|friend|doggy|little\s+\w+))?|robot|buddy|friend|doggy|oh|ok(?:ay)?|alright|all\s+right|so|well|um+|uh+|er+|"
    r"hmm+|now|and|also|yeah|yes|then|first(?:\s+of\s+all)?|next(?!\s+to)|finally|by\s+the\s+way|right(?=\s*,)|"
    r"(?:could|can|would|will)\s+you(?:\s+please)?|please|i\s+(?:want|need|would\s+like|'d\s+like)\s+you\s+to|"
    r"i'd\s+like\s+you\s+to|you\s+(?:should|need\s+to|have\s+to|must)|let's|lets|just|actually|"
    r"(?:no,?\s+wait|wait,?\s+no|sorry|oops|i\s+mean|i\s+meant|scratch\s+that|correction|my\s+bad|rather|no))"
    r"\b[\s,!:—–-]*",
    re.I,
)
_SPLIT_RE = re.compile(
    r"(?<!\d)[.!?;]+(?!\d)|,?\s*\b(?:and\s+then|after\s+that|afterwards|then|next(?!\s+to)|and\s+finally|finally)\b,?"
    r"|,\s*and\b|\band\s+(?=(?:turn|walk|go|head|move|stop|continue|keep|follow|proceed|cross|face|rotate)\b)",
    re.I,
)
_NUM_RE = re.compile(r"\b\d+(?:\.\d+)?\b|\b(?:one|two|three|four|five|six|seven|eight|nine|ten)\b(?=\s+(?:met|step|pace|yard|feet|foot|m\b))", re.I)
_DIR_RE = re.compile(r"\b(left|right)\b", re.I)
_AT_PLACE_RE = re.compile(r"\b(?:at|near|by|after|past|from|beside)\s+(?:the|a|an)\s+[\w-]+(?:\s+[\w-]+)?", re.I)
_TURN_VERB_RE = re.compile(r"\b(?:turn(?:s|ing)?|rotat(?:e|es|ing)|make\s+an?\s+(?:left|right)(?:\s+turn)?)\b", re.I)
_INLINE_FILLER_RE = re.compile(r"[,\s]+\b(?:uh+|um+|er+|erm|hmm+)\b[,]?(?=\s)", re.I)


@dataclass
class _Clause:
    text: str
    stop: bool = False  # the robot should stop at the end of this one
    end: str | None = None  # end condition fixed by a merged "stop next to it"


@dataclass
class _Intent:
    kind: str  # "turn" | "move"
    direction: str | None  # "left" | "right"
    colour: str | None  # palette colour of the target, if any
    noun: str
    see: bool  # the end condition is "see" rather than "reach"
    face: bool  # the subtask asks to face / head toward the target
    walk: bool = False  # a turn subtask that then walks to its target ("turn left and go to the red cart")


@dataclass
class _View:
    """One shrunken camera image and what the rules computed from it, each once: palette labels, ground shares,
    blobs by colour."""

    img: np.ndarray
    labels: np.ndarray | None = None
    ground: tuple[float, float] | None = None
    blobs: dict[str, hv.Blob | None] = field(default_factory=dict)


@dataclass
class _Decision:
    action: str
    n: int  # 1-based subtask number the statement is about
    change: tuple[str, str] | None  # (from, to) or None for "keeps state of"
    state: str
    thought: str

    def render(self) -> str:
        st = f"changes from {self.change[0]} to {self.change[1]}" if self.change else f"keeps state of {self.state}"
        return (f"<thought> {self.thought} </thought>\n<action> {self.action} </action>\n"
                f"<subtask_state> Subtask NO.{self.n} {st} </subtask_state>")


Share = Annotated[float, UNIT]  # a fraction of the image's width, height or area


class HeuristicVLM(BaseChatModel):
    """Rule-based stand-in for planner, decision-maker and classifier. See the module docstring for the rules and
    conf/vlm/heuristic.yaml for every setting (thresholds are fractions of the image)."""

    def __init__(
        self,
        name: str = "heuristic:rules-v2",
        centre_tol: Share = 0.12,
        rotate_tol: Share = 0.3,
        reach_area: Share = 0.06,
        reach_bottom: Share = 0.93,
        see_area: Share = 0.001,
        near_area: Share = 0.03,
        near_bottom: Share = 0.85,
        strict_bottom: Share = 0.97,
        firm_factor: Annotated[float, POS] = 1.5,
        open_frac: Share = 0.6,
        block_frac: Share = 0.3,
        clear_frac: Share = 0.5,
        clear_minus: Share = 0.1,
        colour_dist: Annotated[float, NONNEG] = 40.0,
        lightness_weight: Annotated[float, NONNEG] = 0.5,
        diff_thr: Annotated[int, NONNEG] = 12,
        label_box: Annotated[tuple[int, int] | list[int], NONNEG] = (72, 48),
        tall_frac: Share = 0.25,
        object_frac: Share = 0.25,
        horizon: Share = 0.4,
        c_plus: Annotated[tuple[int, int, int] | list[int], BYTE] = (185, 225, 255),
        c_minus: Annotated[tuple[int, int, int] | list[int], BYTE] = (210, 210, 255),
        t_z: Annotated[float, RATIO] = T_Z,
        b_z: Annotated[float, RATIO] = B_Z,
        h_z: Annotated[float, RATIO] = H_Z,
        analysis_width: Annotated[int, at.Ge(16)] = 320,
        noise: Annotated[float, NONNEG] = 0.0,
    ):
        vars(self).update({k: v for k, v in locals().items() if k != "self"})  # every setting under its own name
        self.diff_thr = int(diff_thr)
        self.label_box = (int(label_box[0]), int(label_box[1]))
        self.c_plus = tuple(int(c) for c in c_plus)
        self.c_minus = tuple(int(c) for c in c_minus)
        self.zone = (t_z, b_z, h_z)
        self.analysis_width = int(analysis_width)
        self.noise = float(noise)
        colours = hv.load_palette()
        self.palette = hv.Palette(colours, max_dist=colour_dist, l_weight=lightness_weight)
        self.palette.label(np.zeros((1, 1, 3), np.uint8))  # build the colour table now, not in the first call
        self.colour_words = tuple(self.palette.names) + tuple(c for c in _EXTRA_COLOURS if c not in colours)
        self.known_nouns = tuple(sorted((str(n).lower() for n in LANDMARK_NOUNS), key=len, reverse=True))
        self._colour_re = re.compile(r"\b(" + "|".join(map(re.escape, self.colour_words)) + r")\b", re.I)

    def cache_identity(self) -> str:
        """The reply-cache key part: every setting (``tea.core.params.cache_key``; all change the answers), the zone's
        three as one ``zone`` entry as keys always had them, and what the rules read besides their settings: the
        palette, its colour words and the landmark nouns."""
        key = cache_key(self, colour_dist=self.palette.max_dist, lightness_weight=self.palette.l_weight)
        key["zone"] = [key.pop(k) for k in ("t_z", "b_z", "h_z")]
        key.update(colour_words=self.colour_words, known_nouns=self.known_nouns,
                   palette=dict(zip(self.palette.names, self.palette.bgr.reshape(-1, 3).tolist())))
        return json.dumps(key, sort_keys=True, default=str)

    # ------------------------------------------------------------------ protocol

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        t0 = time.perf_counter()
        task = list(itertools.takewhile(lambda m: m.role != "assistant", messages))  # the task, no repair turns
        system = "\n".join(m.joined_text() for m in task if m.role == "system")
        role = detect_role(system or "\n".join(m.joined_text() for m in task))
        # image parts may be frames (decoded or drawn here, once, on first use) or plain arrays
        parts: list = [as_array(p) if is_image(p) else p for m in task if m.role == "user" for p in m.content]
        rng = self._rng(messages, gen) if self.noise > 0 else None
        if role == "planner":
            text = self._plan(parts)
        elif role == "decider":
            text = self._decide(parts, rng)
        elif role == "classifier":
            text = self._classify(parts, rng)
        else:
            text = "I am a rule-based stand-in and cannot tell what this conversation asks for."
        text = _answer_in_prompt_tags(text, system)
        prompt_words = sum(len(t.split()) for m in messages for t in m.texts)
        return ChatReply(text, prompt_words, len(text.split()), time.perf_counter() - t0, model=self.name)

    def _rng(self, messages: list[Message], gen: GenerationConfig | None = None) -> np.random.Generator:
        seed = "" if gen is None or gen.seed is None else f"\x00seed={int(gen.seed)}"
        return np.random.default_rng(int(messages_digest(messages, self.name + seed)[:16], 16))

    # ------------------------------------------------------------------ planner

    def _landmark(self, text: str) -> tuple[str, str] | None:
        """First "<colour> <noun>" in ``text`` as (colour, noun); noun may be "" ("the blue one")."""
        for m in self._colour_re.finditer(text):
            rest = text[m.end() :].lower().lstrip()
            for known in self.known_nouns:  # the synthetic world's nouns, longest first ("water tank")
                if re.match(re.escape(known) + r"\b", rest):
                    return m.group(1).lower(), known
            words = re.findall(r"[a-z][a-z'-]*", rest)[:2]
            noun: list[str] = []
            for w in words:
                if w in _STOPWORDS or _MOVE_RE.fullmatch(w):
                    break
                noun.append(w)
            return m.group(1).lower(), " ".join(noun)
        return None

    def _apply_fix(self, prior: str, fix: str) -> str:
        """Apply the correction text ``fix`` (markers stripped) to ``prior``; see the module docstring."""
        fix = fix.strip(" ,.!—–-")
        if not fix:
            return prior
        if _MOVE_RE.search(fix) and not re.fullmatch(r"(?:to\s+)?(?:the\s+)?\w+\s+\w+", fix, re.I):
            return fix  # a whole new clause replaces the corrected one
        out = prior
        leftover = fix
        lm_fix = self._landmark(fix)
        pc = list(self._colour_re.finditer(out))
        if lm_fix and pc:
            m = pc[-1]
            out = out[: m.start()] + lm_fix[0] + out[m.end() :]
            if lm_fix[1] and lm_fix[1] != "one":
                # replace the noun after that colour too
                tail = out[m.start() + len(lm_fix[0]) :]
                old = self._landmark(out[m.start() :])
                if old and old[1]:
                    tail = re.sub(r"^\s+" + re.escape(old[1]), " " + lm_fix[1], tail, count=1, flags=re.I)
                out = out[: m.start() + len(lm_fix[0])] + tail
            leftover = ""
        dm = _DIR_RE.search(fix)
        pd = list(_DIR_RE.finditer(out))
        if dm and pd:
            m = pd[-1]
            out = out[: m.start()] + dm.group(1).lower() + out[m.end() :]
            leftover = leftover.replace(dm.group(0), "", 1)
        nm = _NUM_RE.search(fix)
        pn = list(_NUM_RE.finditer(out))
        if nm and pn:
            m = pn[-1]
            out = out[: m.start()] + nm.group(0) + out[m.end() :]
            leftover = ""
        if lm_fix and not pc:
            out = out.rstrip(" ,") + " " + leftover.strip(" ,")  # "turn left, sorry, right at the blue pot"
        return out

    def _clauses(self, instruction: str) -> tuple[list[_Clause], int, int]:
        """Kept clauses, the number dropped and the number of corrections applied."""
        raw = [c for c in _SPLIT_RE.split(instruction) if c and c.strip(" ,")]
        kept: list[_Clause] = []
        dropped = fixes = 0
        for c in raw:
            c = _INLINE_FILLER_RE.sub(" ", c.strip())
            m = _FIX_RE.search(c)
            # "actually" opening a clause is only a filler; after a movement it corrects it ("... - actually no, ...")
            strong = m is not None and (
                not m.group(0).lower().startswith("actually") or bool(_MOVE_RE.search(c[: m.start()]))
            )
            if m and strong:
                prefix = _strip_fillers(c[: m.start()])
                fix = _strip_fillers(c[m.end() :])
                if prefix and _MOVE_RE.search(prefix):
                    c = self._apply_fix(prefix, fix)
                    fixes += 1
                elif kept:
                    kept[-1].text = self._apply_fix(kept[-1].text, fix)
                    fixes += 1
                    continue
                else:
                    c = fix
            c = _strip_fillers(c)
            c = re.sub(r"[\s,]*\bplease\b[\s,]*$", "", c, flags=re.I).strip(" ,—–-")
            c = re.sub(r"\s+", " ", c)
            c = self._drop_asides(c)
            if not c or not _MOVE_RE.search(c) or re.match(r"^(?:i|we|my|our)\b", c, re.I):
                dropped += 1
                continue
            kept.append(_Clause(c))
        return self._join_turns(kept), dropped, fixes

    def _join_turns(self, clauses: list[_Clause]) -> list[_Clause]:
        """A bare turn ("turn left at the blue bench") and the walk after it ("walk to the red pots") are one
        subtask, as a person would list them; the decision rule for "turn ... and go to X" handles both parts."""
        out: list[_Clause] = []
        for c in clauses:
            prev = out[-1] if out else None
            if (
                prev is not None
                and not prev.stop
                and _TURN_VERB_RE.search(prev.text)
                and not self._landmark(_AT_PLACE_RE.sub(" ", prev.text))
                and not _TURN_VERB_RE.search(c.text)
                and self._landmark(c.text)
            ):
                prev.text = f"{prev.text.rstrip(' ,.')} and {c.text[0].lower() + c.text[1:]}"
                prev.stop, prev.end = c.stop, c.end
                continue
            out.append(c)
        return out

    def _drop_asides(self, clause: str) -> str:
        """Drop comma-separated tails with no movement, colour or direction: ", it's not far", ", careful"."""
        parts = [p for p in re.split(r"\s*,\s*", clause)]
        keep = [parts[0]] + [
            p for p in parts[1:] if _MOVE_RE.search(p) or self._colour_re.search(p) or _DIR_RE.search(p)
        ]
        return ", ".join(k for k in keep if k)

    def _end_of(self, text: str, turn: re.Match | None) -> str:
        u = re.search(r"\b(?:until|till)\s+(.*)$", text, re.I)
        if u:
            cond = u.group(1).strip(" ,.")
            return cond if re.match(r"(?:you|it|the\s+robot)\b", cond, re.I) else f"you reach {cond}"
        lm = self._landmark(_AT_PLACE_RE.sub(" ", text) if turn else text)
        if turn and lm:
            return f"the {lm[0]} {lm[1]}".rstrip() + " is straight ahead"
        if turn:
            return f"the turn to the {turn.group(1).lower()} is complete"
        if lm:
            verb = "have passed" if re.search(r"\bpast\b|\bpass(?:es|ing)?\b", text, re.I) else "are next to"
            return f"you {verb} the {lm[0]} {lm[1]}".rstrip()
        return f"you have finished this: {text[0].lower() + text[1:]}"

    def _plan(self, parts: list) -> str:
        text = "\n".join(p for p in parts if isinstance(p, str))
        m = re.search(r"<instruction>(.*?)</instruction>", text, re.S | re.I)
        instruction = (m.group(1) if m else text).strip()
        clauses, dropped, fixes = self._clauses(instruction)
        # stop clauses: a bare "stop" joins the subtask before it; a middle "stop at X" becomes "walk up to X"
        merged: list[_Clause] = []
        for i, c in enumerate(clauses):
            verbs = [v.lower() for v in _MOVE_RE.findall(c.text)]
            is_stop = bool(verbs) and all(v.startswith("stop") for v in verbs)
            last = i == len(clauses) - 1
            if is_stop and last and merged:
                lm, plm = self._landmark(c.text), self._landmark(merged[-1].text)
                if lm and lm != plm:
                    merged.append(_Clause(f"Walk to the {lm[0]} {lm[1]}".rstrip() + " and stop there", stop=True))
                else:
                    merged[-1].stop = True
                    if plm and re.search(r"\b(?:at|next\s+to|near|by|beside|in\s+front\s+of|there)\b", c.text, re.I):
                        merged[-1].end = f"you are next to the {plm[0]} {plm[1]}".rstrip()
                continue
            if is_stop and not last:
                rest = re.sub(r"^.*?\bstop(?:ping)?\s*", "", c.text, flags=re.I)
                if self._landmark(rest):
                    merged.append(_Clause("Walk up to " + rest))
                continue  # a mid-route "stop" with no place: nothing to do
            merged.append(c)
        if not merged:
            merged = [_Clause("Walk forward along the path")]
        if len(merged) == 1:
            c = merged[0]
            lm = self._landmark(c.text)
            if lm and not _TURN_RE.search(c.text):
                name = f"{lm[0]} {lm[1]}".rstrip()
                merged = [_Clause(c.text), _Clause(f"Stop next to the {name}", stop=True)]
            else:
                merged.append(_Clause("Stop where you are", stop=True))
        items = []
        for i, c in enumerate(merged):
            txt = c.text[0].upper() + c.text[1:]
            turn = _TURN_RE.search(txt)
            last = i == len(merged) - 1
            end = c.end or self._end_of(txt, turn)
            if last:
                if txt.lower().startswith("stop where"):
                    end = "the previous subtask is done"
                elif txt.lower().startswith("stop next to"):
                    end = f"you are next to {txt[13:]}"
                end = "Stop when " + re.sub(r"^stop\s+when\s+", "", end, flags=re.I)
                if not re.search(r"\bstop\b", txt, re.I):
                    txt += " and stop"
            else:
                end = re.sub(r"\bstop(?:ping)?\b", "pause", end, flags=re.I)
            start = "always" if i == 0 else f"after subtask {i} is done"
            items.append({"step": i + 1, "subtask": txt, "start_condition": start, "end_condition": end})
        thought = (
            f"The instruction has {len(items)} movement part(s) in order; I left out {dropped} greeting or aside "
            f"part(s) and applied {fixes} self-correction(s). Only the last subtask stops the robot."
        )
        return f"<thought> {thought} </thought>\n<subtask_list>\n{json.dumps(items)}\n</subtask_list>"

    # ------------------------------------------------------------------ decision-maker

    def _intent(self, st: dict | None) -> _Intent | None:
        if st is None:
            return None
        text = str(st.get("subtask", ""))
        end = str(st.get("end_condition", ""))
        turn = _TURN_RE.search(text)
        colour = noun = None
        srcs = (text, end)
        if turn:  # "turn left at the blue bench": where the turn happens is not what to face
            srcs = tuple(_AT_PLACE_RE.sub(" ", t) for t in srcs)
        for src in srcs:
            lm = self._landmark(src)
            if lm and lm[0] in self.palette.names:
                colour, noun = lm
                break
        both = end + " " + text
        see = re.search(r"\b(?:see|sees|seeing|spot|notice|visible|appears?|in\s+sight|in\s+view)\b", both, re.I)
        if re.search(r"\b(?:in\s+front\s+of|close|next\s+to|reach\w*|beside|get\s+to)\b", both, re.I):
            see = None  # "until you see it right in front of you" means reaching it
        face = re.search(r"\b(?:fac(?:e|ing)|toward|towards|head\s+to)\b", text, re.I)
        direction = None if not turn else "left" if turn.group(1).lower() == "around" else turn.group(1).lower()
        walk = bool(turn and colour and _MOVE_RE.search(_TURN_VERB_RE.sub(" ", text[turn.end() :])))
        return _Intent("turn" if turn else "move", direction, colour, noun or "", see=see is not None and not turn,
                       face=face is not None, walk=walk)

    def _find(self, view: _View, colour: str | None) -> hv.Blob | None:
        k = None if colour is None else self.palette.index(colour)
        if k is None:
            return None
        if colour not in view.blobs:
            if view.labels is None:
                view.labels = self.palette.label(view.img)
            view.blobs[colour] = hv.largest_blob(view.labels == k, self.see_area,
                                                 skip_top_touching=bool(self.palette.achromatic[k]))
        return view.blobs[colour]

    def _ground(self, view: _View) -> tuple[float, float]:
        """Shares of ground-looking pixels (grey/brown/green) right ahead and further ahead, below the horizon."""
        if view.ground is not None:
            return view.ground
        img = view.img
        hsv = hv.hsv_of(img)
        h, w = img.shape[:2]
        hz = hv.estimate_horizon(hsv, default=self.horizon)
        H, S, V = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        ground = ((S < 45) & (V >= 45) & (V <= 215)) | ((H >= 5) & (H <= 90) & (S >= 40) & (V >= 30) & (V <= 230))
        c0, c1 = int(0.38 * w), int(0.62 * w)
        near = ground[int(0.75 * h) :, c0:c1].mean()
        y0 = min(h - 1, int((hz + 0.04) * h))
        y1 = max(y0 + 1, int((hz + 0.2) * h))
        far = ground[y0:y1, int(0.44 * w) : int(0.56 * w)].mean()
        view.ground = (float(near), float(far))
        return view.ground

    def _rule(self, it: _Intent, nxt: _Intent | None, view: _View) -> tuple[str, bool, str]:
        """(action while not done, done?, observation text) for the current subtask."""
        if it.kind == "turn" and it.walk:
            b = self._find(view, it.colour)
            if b and (abs(b.offset) <= self.centre_tol or (abs(b.offset) <= self.rotate_tol and b.area >= 0.01)):
                # facing the target already: the walking half of the subtask
                it = _Intent("move", None, it.colour, it.noun, see=False, face=False)
        if it.kind == "turn":
            colour = it.colour or (nxt.colour if nxt else None)
            rot = LEFT if it.direction == "left" else RIGHT
            if colour:
                b = self._find(view, colour)
                if b and abs(b.offset) <= self.centre_tol:
                    return FORWARD, True, f"the {colour} target is straight ahead (x={b.cx:.2f}), so the turn is complete"
                if b:
                    toward = LEFT if b.offset < 0 else RIGHT
                    return toward, False, f"I see the {colour} target at x={b.cx:.2f}, not yet centred, so I rotate toward it"
                return rot, False, f"the {colour} target is not in view yet, so I keep turning {it.direction}"
            near, far = self._ground(view)
            if near >= self.open_frac and far >= self.open_frac:
                return FORWARD, True, f"open ground lies ahead ({near:.0%} near, {far:.0%} far), so the turn is complete"
            return rot, False, f"the way ahead is not open yet ({near:.0%} near, {far:.0%} far), so I keep turning {it.direction}"
        # move subtask
        if it.colour:
            b = self._find(view, it.colour)
            name = f"{it.colour} {it.noun}".rstrip()
            if b is None:
                return FORWARD, False, f"I cannot see the {name} yet, so I walk on along the way ahead"
            where = f"the {name} covers {b.area:.1%} of the view at x={b.cx:.2f}, its bottom at {b.bottom:.0%} height"
            if it.see:
                return FORWARD, True, where + ", so it is in sight now"
            if b.area >= self.reach_area * size_prior(it.noun) or b.bottom >= self.reach_bottom:
                return FORWARD, True, where + ", so I have reached it"
            tol = self.centre_tol if it.face else self.rotate_tol
            if abs(b.offset) > tol:
                return (LEFT if b.offset < 0 else RIGHT), False, where + ", off to the side, so I rotate toward it"
            return FORWARD, False, where + ", still ahead of me, so I walk toward it"
        if nxt is not None and nxt.colour:
            b = self._find(view, nxt.colour)
            if b is not None:
                return FORWARD, True, f"the {nxt.colour} target of the next subtask came into view, so this part is done"
            return FORWARD, False, f"the {nxt.colour} target of the next subtask is not in view yet, so I keep going"
        near, _ = self._ground(view)
        if near < self.open_frac:
            return FORWARD, True, f"the ground ahead is no longer open ({near:.0%}), so this part is done"
        return FORWARD, False, f"open ground continues ahead ({near:.0%}), so I keep walking"

    def _after_done(self, nxt: _Intent | None, view: _View) -> str:
        if nxt is None:
            return STOP
        if nxt.kind == "turn":
            return LEFT if nxt.direction == "left" else RIGHT
        b = self._find(view, nxt.colour)
        if b is not None and abs(b.offset) > self.rotate_tol:
            return LEFT if b.offset < 0 else RIGHT
        return FORWARD

    def _base_decision(self, subtasks: list[dict], view: _View) -> tuple[_Decision, _Intent | None]:
        n = len(subtasks)
        states = [str(s.get("state", "")).lower() for s in subtasks]
        if states and not any(states):
            states[0] = "doing"
        cur = next((i for i, s in enumerate(states) if s != "done"), None)
        if cur is None:
            return _Decision(STOP, max(n, 1), None, "done", "Every subtask is done, so I stop here."), None
        it = self._intent(subtasks[cur])
        nxt = self._intent(subtasks[cur + 1]) if cur + 1 < n else None
        assert it is not None
        last = cur == n - 1
        action, done, obs = self._rule(it, nxt, view)
        head = f"Subtask {cur + 1} asks: {subtasks[cur].get('subtask', '')!s}. "
        if states[cur] != "doing":
            if action == STOP:
                action = FORWARD
            return _Decision(action, cur + 1, (states[cur] or "pending", "doing"), "doing", head + f"I start it: {obs}."), it
        if done:
            action = self._after_done(nxt, view)
            tail = "it was the last one, so I stop." if last else f"I go on with subtask {cur + 2}."
            return _Decision(action, cur + 1, ("doing", "done"), "done", head + f"{obs[0].upper() + obs[1:]}; {tail}"), it
        return _Decision(action, cur + 1, None, "doing", head + f"{obs[0].upper() + obs[1:]}."), it

    def _decide(self, parts: list, rng: np.random.Generator | None) -> str:
        text = "\n".join(p for p in parts if isinstance(p, str))
        imgs = [p for p in parts if isinstance(p, np.ndarray)]
        subtasks = _parse_subtasks(text)
        if not imgs or not subtasks:
            d = _Decision(FORWARD, 1, None, "doing", "I have no usable image or subtask list, so I walk on carefully.")
            return d.render()
        view = _View(hv.shrink(imgs[0], self.analysis_width))
        d, it = self._base_decision(subtasks, view)
        if len(imgs) >= 2 and it is not None:
            d = self._rethink(d, it, subtasks, view, hv.shrink(imgs[1], view.img.shape[1]))
        if rng is not None and rng.random() < self.noise:
            others = [a for a in ACTIONS if a != d.action]
            d.action = others[int(rng.integers(len(others)))]
            d.thought += " (On second glance I change my mind.)"
        return d.render()

    def _rethink(self, d: _Decision, it: _Intent, subtasks: list[dict], view: _View, map_small) -> _Decision:
        small = view.img
        h, w = small.shape[:2]
        # only the lower half matters (the zone and the side comparison): decode just that
        y0 = h // 2
        plus = np.zeros((h, w), bool)
        minus = np.zeros((h, w), bool)
        if map_small.shape != small.shape:
            import cv2

            map_small = cv2.resize(map_small, (w, h), interpolation=cv2.INTER_AREA)
        if map_small.ndim == 3:
            plus[y0:], minus[y0:] = hv.read_map(small[y0:], map_small[y0:], self.c_plus, self.c_minus, self.diff_thr)

        zone = zone_mask(h, w, *self.zone)
        s_plus, s_minus = zone_fraction(plus, zone), zone_fraction(minus, zone)
        seen = f"The map marks {s_plus:.0%} of the ground just ahead traversable and {s_minus:.0%} not."
        n = len(subtasks)
        last = d.n == n
        b = self._find(view, it.colour)
        if d.action == FORWARD and s_minus > self.block_frac:
            near = b is not None and (b.area >= self.near_area * size_prior(it.noun) or b.bottom >= self.near_bottom)
            if near and d.state == "doing" and d.change is None:
                nxt = self._intent(subtasks[d.n]) if d.n < n else None
                act = STOP if last else self._after_done(nxt, view)
                return _Decision(act, d.n, ("doing", "done"), "done",
                                 seen + f" The blocked ground is at the {it.colour} target I was heading for, so subtask {d.n} is done.")
            lower = slice(int(0.5 * h), h)
            left = int(np.count_nonzero(plus[lower, : w // 2]))
            right = int(np.count_nonzero(plus[lower, w // 2 :]))
            if left == right:
                side = LEFT if (b is not None and b.offset < 0) or it.direction == "left" else RIGHT
            else:
                side = LEFT if left > right else RIGHT
            word = "left" if side == LEFT else "right"
            return _Decision(side, d.n, d.change, d.state,
                             seen + f" Walking on is unsafe, and there is more traversable ground to the {word}, so I rotate {word}.")
        if d.action == STOP and s_plus > self.clear_frac and s_minus < self.clear_minus:
            firm = b is not None and (
                # capped: a big building near enough already fills the frame and cannot grow much more
                b.area >= min(self.firm_factor * self.reach_area * size_prior(it.noun), 0.25)
                or b.bottom >= self.strict_bottom
            )
            if not firm and d.change == ("doing", "done"):
                return _Decision(FORWARD, d.n, None, "doing",
                                 seen + " The way ahead is clear and the target is not close enough yet, so I walk on.")
        d.thought = seen + " " + d.thought + " The map agrees with this choice."
        return d

    # ------------------------------------------------------------------ classifier

    def _classify(self, parts: list, rng: np.random.Generator | None) -> str:
        text = "\n".join(p for p in parts if isinstance(p, str))
        m = re.search(r"<robot_(?:identity|information)>(.*?)</robot_(?:identity|information)>", text, re.S | re.I)
        identity = (m.group(1) if m else "").strip()
        base, overlays = _split_images(parts)
        if base is None:
            return "<thought_summary> No camera image was given. </thought_summary>\n<traversable_seg>  </traversable_seg>\n<non-traversable_seg>  </non-traversable_seg>"
        who, allowed = _ROBOT_KINDS[_identity_class(identity)]
        small = hv.shrink(base, self.analysis_width)
        cat, hz = hv.categorise(small, self.palette)
        hsv = hv.hsv_of(small)
        pos, neg, notes = [], [], []
        for num, ov in overlays:
            # decode at full size, then shrink the mask: shrinking the overlay first would smear its edge
            full = hv.recover_mask(base, ov, self.label_box, self.diff_thr)
            mask = hv.shrink_mask(full, small.shape[:2])
            label = self._region(mask, cat, hz, hsv)
            ok = label in allowed
            if rng is not None and rng.random() < self.noise:
                ok = not ok
            (pos if ok else neg).append(num)
            notes.append(f"{num}: {label}, {'traversable' if ok else 'not traversable'}")
        summary = f"{who}: " + "; ".join(notes) + "." if notes else "There are no segments."
        return (
            f"<thought_summary> {summary} </thought_summary>\n"
            f"<traversable_seg> {', '.join(map(str, sorted(pos)))} </traversable_seg>\n"
            f"<non-traversable_seg> {', '.join(map(str, sorted(neg)))} </non-traversable_seg>"
        )

    def _region(self, mask: np.ndarray, cat: np.ndarray, hz: float, hsv: np.ndarray) -> str:
        """Coarse class name of the masked region; see the module docstring for the order of the rules."""
        h, w = mask.shape
        n = int(np.count_nonzero(mask))
        if n == 0:
            return "unclear region"
        ys, xs = np.nonzero(mask)
        frac = np.bincount(cat[ys, xs], minlength=hv.N_CATEGORIES) / n
        above = float(np.mean(ys < hz * h))
        top, bottom = ys.min() / h, (ys.max() + 1) / h
        bw, bh = (xs.max() - xs.min() + 1) / w, bottom - top
        if frac[hv.SKY] > 0.5 and (top == 0 or above > 0.6):
            return "sky"
        if frac[hv.LANDMARK] > self.object_frac:
            return "coloured object"
        if frac[hv.WATER] > 0.5 and above < 0.3:
            return "water"
        if above > self.tall_frac:
            veg = frac[hv.GREEN] + frac[hv.DARK]
            return "trees or tall crops" if veg > 0.4 else "fence, wall or other upright structure"
        if bh * h > 0.8 * bw * w and n < 0.1 * h * w and bottom < 0.97:
            return "upright object"
        green, brown, grey = frac[hv.GREEN], frac[hv.BROWN], frac[hv.GREY]
        if (0.08 <= green < 0.5 and brown >= 0.4) or (green >= 0.2 and brown >= 0.2 and green + brown > 0.6):
            return "sparse plants"  # soil with a sprinkle of young plants (bare dirt has < 7 % green)
        best = max((grey, "paved road"), (brown, "dirt"), (green, "meadow"))
        if best[0] < 0.5:
            return "mixed or unclear region"
        if best[1] == "meadow":
            v = float(hsv[ys, xs, 2].mean())
            if v < 85:  # dense crop rows and bushes are much darker than meadow grass
                return "bushes or dense crops"
        return best[1]


# ---------------------------------------------------------------------- helpers

# robot kind -> (how the summary opens, the region classes it can traverse)
_ROBOT_KINDS = {
    "legged": ("For a legged robot", {"paved road", "dirt", "meadow", "sparse plants"}),
    "wheeled": ("For a wheeled robot", {"paved road", "dirt"}),
    "other": ("For this robot", {"paved road", "dirt", "meadow"}),
    "none": ("No robot identity is given, so I judge cautiously", {"paved road", "dirt"}),
}


# How large a landmark looks when the robot stands next to it, relative to a barrel-sized object (a VLM knows a
# shed is big and a flower pot small). Keys match as substrings of the noun; the first match wins.
SIZE_PRIOR: tuple[tuple[str, float], ...] = (
    ("pot", 0.2), ("flower", 0.3), ("bucket", 0.3), ("sign", 1.0), ("barrel", 1.0), ("cart", 1.0),
    ("bench", 1.2), ("tank", 2.0), ("gate", 2.0), ("car", 3.0), ("tractor", 3.0), ("shed", 4.0),
    ("house", 4.0), ("barn", 4.0), ("building", 4.0), ("greenhouse", 4.0),
)


def size_prior(noun: str) -> float:
    return next((f for key, f in SIZE_PRIOR if key in noun.lower()), 1.0)


def _identity_class(identity: str) -> str:
    t = identity.lower()
    if not t.strip():
        return "none"
    if re.search(r"\b(?:dog|quadruped|legged|legs?|four-leg\w*|hexapod|walking robot)\b", t):
        return "legged"
    return "wheeled" if re.search(r"\b(?:wheel\w*|tractor|cart|rover|car|vehicle|tracked)\b", t) else "other"


def detect_role(system: str) -> str:
    """"planner" | "decider" | "classifier" | "unknown", from the system prompt text."""
    if "<traversable_seg>" in system or "<traversable_segments>" in system:
        return "classifier"
    if "<action>" in system:
        return "decider"
    i = system.find("Output format")
    if i >= 0 and "<subtask_list>" in system[i:]:
        return "planner"
    return "unknown"


def _strip_fillers(s: str) -> str:
    s = s.strip(" ,")
    while True:
        t = _FILLER_RE.sub("", s, count=1).strip(" ,")
        if t == s:
            return s
        s = t


def _parse_subtasks(text: str) -> list[dict]:
    m = re.search(r"<subtask_list>(.*?)</subtask_list>", text, re.S | re.I)
    body = (m.group(1) if m else text).strip()
    try:
        data = json.loads(body)
        if isinstance(data, dict):
            data = data.get("subtasks") or data.get("subtask_list") or [data]
        return [d for d in data if isinstance(d, dict)]
    except (ValueError, TypeError):
        pass
    out = []  # tolerate a non-JSON list: pick out objects one by one
    for obj in re.findall(r"\{[^{}]*\}", body):
        try:
            out.append(json.loads(obj))
        except ValueError:
            continue
    return out


def _split_images(parts: list) -> tuple[np.ndarray | None, list[tuple[int, np.ndarray]]]:
    """(camera image, [(segment number, overlay)]) from the classifier's user parts."""
    base = None
    overlays: list[tuple[int, np.ndarray]] = []
    pending_num = None
    for p in parts:
        if isinstance(p, str):
            nums = re.findall(r"Segment\s+(\d+)", p)
            if nums:
                pending_num = int(nums[-1])
            continue
        if base is None:
            base = p
        elif pending_num is not None:
            overlays.append((pending_num, p))
            pending_num = None
        else:
            overlays.append((len(overlays) + 1, p))
    return base, overlays


def _answer_in_prompt_tags(text: str, system: str) -> str:
    """The reply in the tags the system prompt asks for, where it asks for the released code's tag names
    (``<traversable_segments>``, ``<state>``) instead of the paper's."""
    if "<traversable_segments>" in system:
        text = re.sub(r"<(/?)(non-)?traversable_seg>", lambda m: f"<{m.group(1)}{m.group(2) or ''}traversable_segments>",
                      text)
    if "<state>" in system and "<subtask_state>" not in system:
        text = re.sub(r"<(/?)subtask_state>", r"<\1state>", text)
    return text


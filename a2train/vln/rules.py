"""Rule parser: an instruction → ordered ``(action, landmark)`` sub-tasks, standard library only.

FG-R2R-style chunking by grammar, as in the A²Nav heuristic baseline, made precise by
the labelling guide: a left-to-right scan over the words of each sentence keeps the
current verb (walk / stop / turn / look / enter ...) and the last trigger (a
preposition such as *past*, *through*, *into*, *out of*, *toward*); each noun phrase
that follows a trigger becomes a landmark, and the (verb class, trigger) pair decides
its action. A preposition right after a landmark only locates it ("the door *on the
left*") unless it is a path preposition ("down the hall *to* the door"). A second pass
applies the guide's merging rules (an approach followed by an act on the same
landmark keeps the act, a heading toward something adds nothing when the sentence has
another landmark, a stop described by two objects is one sub-task, ...).

>>> [(s.action, s.landmark) for s in parse_rules("Exit the bedroom, walk past the couch and stop at the fridge.")]
[('exit', 'bedroom'), ('goPast', 'couch'), ('goTo', 'fridge')]
>>> parse_rules("Turn left and go straight.")
[]
>>> parse_rules("")
[]
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from . import lexicon as L
from .subtask import SubTask, head_noun

MAX_NP_WORDS = 7
"""Longest landmark noun phrase, in words (longer ones are cut: R2R landmarks are short)."""
MIN_ENGLISH_SHARE = 0.2
"""Below this share of known English function words (among ≥ 4 words) an instruction is not English → no sub-tasks."""

_TOKEN = re.compile(r"[^\W_]+(?:[-'’][^\W_]+)*|[.,;:!?()\"\n]")
_SENTENCE_END = frozenset(".!?;\n")
_TRIGGER_FIRST = frozenset(k[0] for k in L.TRIGGERS)
_FUNCTION = (L.DETERMINERS | L.CONJUNCTIONS | L.RELATIVES | L.BE | L.AUX | L.SUBORDINATORS | _TRIGGER_FIRST
             | L.NP_BOUNDARY_VERBS | L.ADVERBS)
_ENGLISH = _FUNCTION | frozenset(L.VERBS) | L.ROOMS | L.PASSAGES | L.STAIRS
_NP_START_STOP = L.SUBORDINATORS - {"before", "after"}
_TRAILING = L.TRAILING_DROP | {"of", "the", "to", "with"}
_PARTICLE_NEXT = L.CONJUNCTIONS | (L.ADVERBS - {"back", "front"})   # "go up *and* ...": a particle, no landmark
_PLACES = L.ROOMS | L.PASSAGES
_STOP_REGIONS = (L.ROOMS | L.STAIRS) - L.PASSAGES   # a stop "in the hallway by the front door" is at the door
_PARTICLES = frozenset({"up", "down", "in", "out", "inside", "around", "over"})
_TRIGGERS_BY_FIRST: dict[str, list[tuple[tuple[str, ...], str]]] = {}
for _key, _name in sorted(L.TRIGGERS.items(), key=lambda kv: -len(kv[0])):
    _TRIGGERS_BY_FIRST.setdefault(_key[0], []).append((_key, _name))


class _Tok(NamedTuple):
    w: str
    start: int
    end: int
    punct: bool


@dataclass
class _Item:
    action: str
    words: list[str]
    start: int
    end: int
    sentence: int
    verb_id: int
    verb_kind: str | None
    trigger: str
    chained: bool = False   # the trigger came right after another landmark ("down the ladder *through* ...")

    @property
    def landmark(self) -> str:
        return " ".join(self.words)


@dataclass
class _Verb:
    kind: str
    action: str | None
    base: str
    index: int
    start: int


@dataclass
class _State:
    """What the scan of one sentence knows at the current word."""

    verb: _Verb | None = None
    trigger: tuple[str, int] | None = None        # (name, start char)
    chained: bool = False                         # that trigger followed a landmark directly
    last_trigger: tuple[str, int] | None = None   # for "past the sink and (past) the oven"
    after_np: bool = False
    after_conj: bool = False
    boundary: bool = True
    subordinate: bool = False
    suppress: bool = False
    skip_np: bool = False
    mentions: list[list[str]] = field(default_factory=list)


# --------------------------------------------------------------------------- tokens

def _tokenize(text: str) -> list[_Tok]:
    toks: list[_Tok] = []
    for m in _TOKEN.finditer(text):
        w = m.group().lower().replace("’", "'")
        punct = not w[0].isalnum()
        fixed = L.WORD_FIXES.get(w, w)
        if " " in fixed:   # a fix that splits the token: both parts carry its span
            toks.extend(_Tok(part, m.start(), m.end(), False) for part in fixed.split())
        else:
            toks.append(_Tok(fixed, m.start(), m.end(), punct))
    merged: list[_Tok] = []
    for t in toks:
        if merged and (merged[-1].w, t.w) in L.SPLIT_WORD_FIXES and not t.punct:
            prev = merged.pop()
            t = _Tok(L.SPLIT_WORD_FIXES[(prev.w, t.w)], prev.start, t.end, False)
        merged.append(t)
    return merged


def _sentences(toks: list[_Tok]) -> list[list[_Tok]]:
    out, cur = [], []
    for t in toks:
        if t.punct and t.w in _SENTENCE_END:
            if cur:
                out.append(cur)
            cur = []
        else:
            cur.append(t)
    if cur:
        out.append(cur)
    return out


def _is_english(toks: list[_Tok]) -> bool:
    words = [t.w for t in toks if not t.punct]
    if len(words) < 4:
        return any(w in _ENGLISH for w in words)
    return sum(w in _ENGLISH for w in words) >= MIN_ENGLISH_SHARE * len(words)


def _content(t: _Tok) -> bool:
    return not t.punct and t.w not in _FUNCTION


# --------------------------------------------------------------------------- noun phrases

def _noun_phrase(toks: list[_Tok], i: int) -> tuple[list[str], int]:
    """The landmark noun phrase starting at ``toks[i]`` → (words, index after it); ``[]`` if none."""
    n = len(toks)
    words: list[str] = []
    seen_det = False
    j = i
    while j < n and len(words) < MAX_NP_WORDS:
        t = toks[j]
        w = t.w
        if t.punct:
            break
        nxt = toks[j + 1] if j + 1 < n else None
        if not words:
            if w in L.DETERMINERS:
                seen_det = True
                j += 1
                continue
            if w in L.CONJUNCTIONS or w in L.RELATIVES or w in L.BE or w in _NP_START_STOP:
                break
            if (w in _TRIGGER_FIRST or w in L.AUX) and not seen_det:
                break
            if not seen_det and (w in L.VERBS or w in L.ADVERBS):
                break
            if seen_det and w in L.ADVERBS and not (nxt and _content(nxt)) and w not in L.DIRECTION_WORDS:
                break
            words.append(w)
            j += 1
            continue
        if w == "of" and nxt is not None and not nxt.punct:
            last = words[-1]
            k = j + 1
            dets = []
            while k < n and toks[k].w in L.DETERMINERS:
                dets.append(toks[k].w)
                k += 1
            target = toks[k].w if k < n else ""
            if last in L.MEASURE_WORDS and not (last in L.MEASURE_KEEP and target not in L.STAIRS):
                words, j = [], k           # "one flight of stairs" → stairs
                continue
            if last in L.PART_WORDS or last in L.PASSAGES:
                words += ["of", "the"]     # parts are written "X of the Y"
                j = k
                continue
            if last in L.CONTAINER_WORDS:
                words += ["of", *dets[-1:]]
                j = k
                continue
            break
        if w == "to" and words[-1] in L.PASSAGES:
            k = j + 1
            while k < n and toks[k].w in L.DETERMINERS:
                k += 1
            if k < n and (toks[k].w in L.ROOMS or (k + 1 < n and toks[k + 1].w in L.ROOMS)):
                words += ["to", "the"]     # "doorway to the kitchen"
                j = k
                continue
            break
        if w == "with" and words[-1] in L.GENERIC_REGIONS and "with" not in words:
            words.append("with")
            j += 1
            while j < n and toks[j].w in L.DETERMINERS:
                j += 1
            continue
        if w in L.ADVERBS and nxt is not None and _content(nxt) and w not in ("there", "here", "ahead", "t"):
            words.append(w)                # "the back left corner"
            j += 1
            continue
        if w in _FUNCTION:
            break
        words.append(w)
        j += 1
    while len(words) > 1 and words[-1] in _TRAILING:
        words.pop()
    if words and words[-1] in ("of", "the", "to", "with"):
        words = []
    return words, j


def _is_direction(words: list[str]) -> bool:
    return all(w in L.DIRECTION_WORDS or w in L.NUMBERS or w.isdigit() for w in words) \
        and words[-1] in L.DIRECTION_CORE


def _object_head(words: list[str]) -> str:
    """Head of the thing a part phrase is on ("top of the stairs" → stairs), else the head."""
    if "of" in words:
        return words[-1]
    return head_noun(" ".join(words))


# --------------------------------------------------------------------------- actions

def _resolve(verb: _Verb | None, trigger: str, words: list[str]) -> str | None:
    """(verb, trigger, landmark) → action, or None for no sub-task."""
    head = _object_head(words)
    kind = verb.kind if verb else None
    if trigger == "direct":
        if verb is None or verb.action is None:
            return None
        if verb.base == "follow" and head not in L.ROUTES:
            return "goPast"
        if verb.base in ("take", "use") and head not in L.ROUTES:
            return None
        return verb.action
    if verb is not None and verb.kind == L.DIRECT and verb.action in ("exit", "goInto") and trigger in ("through", "out"):
        return verb.action                 # "exit through the door", "enter through the glass doors"
    stop = kind == L.STOP
    if trigger in ("near", "front", "at", "before", "upto", "until", "toward", "opposite"):
        return "goTo"
    if trigger in ("past", "after"):
        return "goPast"
    if trigger == "by":
        return "goTo" if kind in (L.STOP, L.TURN) else "goPast"
    if trigger in ("between", "behind"):
        return "goTo" if stop else "goPast"
    if trigger == "around":
        return None if words == ["corner"] else ("goTo" if stop else "goPast")
    if trigger == "along":
        return "goThrough" if head in L.ROUTES else "goPast"
    if trigger == "otherside":
        return "goThrough" if head in L.ROUTES else "goPast"
    if trigger == "beyond":
        return "goThrough" if head in L.PASSAGES else "goPast"
    if trigger in ("through", "across", "down", "up", "under", "over"):
        return "goTo" if stop and trigger in ("up", "down") else "goThrough"
    if trigger in ("in", "inside", "into", "onto"):
        return "goTo" if stop else "goInto"
    if trigger == "on":
        return "goTo" if kind in (L.STOP, L.TURN) else "goThrough"
    if trigger == "out":
        return "exit"
    if trigger == "outside":
        return "goTo" if stop else "exit"
    if trigger == "to":
        return "goTo"
    return None


# --------------------------------------------------------------------------- the scan

def _match_trigger(toks: list[_Tok], i: int) -> tuple[str, int] | None:
    """The longest trigger starting at ``toks[i]`` → (name, words), or None."""
    for key, name in _TRIGGERS_BY_FIRST.get(toks[i].w, ()):
        if len(key) == 1 or (i + len(key) <= len(toks) and all(toks[i + k].w == key[k] for k in range(1, len(key)))):
            return name, len(key)
    return None


def _close_clause(s: _State, toks: list[_Tok], i: int, sentence: int, items: list[_Item]) -> None:
    """Decide the landmark of a verb that got none as its clause ends at ``toks[i]``: an
    "exit" / "go out" takes the sentence's last door or region."""
    v = s.verb
    pending = s.trigger
    if v is None or pending is None:
        return
    if pending[0] == "direct" and v.action in ("exit", "goInto"):
        action = v.action
    elif pending[0] in ("out", "outside") and v.kind != L.STOP:
        action = "exit"
    else:
        return
    for words in reversed(s.mentions):
        if _object_head(words) in _PLACES:
            items.append(_Item(action, list(words), v.start, toks[min(i, len(toks) - 1)].end, sentence, v.index,
                               v.kind, "bare"))
            return


def _clause_break(s: _State, toks: list[_Tok], i: int, sentence: int, items: list[_Item]) -> int | None:
    """Decide whether ``toks[i]`` ends a clause (punctuation, a conjunction, a subordinator
    that opens a clause): then close it, reset what the next clause starts from and return
    the index of the word after the break; else None."""
    t = toks[i]
    w = t.w
    n = len(toks)
    nxt = toks[i + 1].w if i + 1 < n else ""
    if t.punct:
        _close_clause(s, toks, i, sentence, items)
        s.trigger = s.last_trigger = None
        s.after_np = s.after_conj = s.suppress = s.skip_np = False
        s.boundary = True
        return i + 1
    if w in L.CONJUNCTIONS:
        _close_clause(s, toks, i, sentence, items)
        s.trigger = None
        s.after_np = False
        s.after_conj = s.boundary = True
        return i + 1
    if w in L.SUBORDINATORS and (w not in ("after", "before", "where", "as") or nxt in L.AUX | {"you", "it"}
                                 or nxt in L.VERBS) and not (w in ("until", "till", "til") and nxt not in L.AUX
                                                             and nxt not in L.VERBS):
        _close_clause(s, toks, i, sentence, items)
        s.trigger = s.last_trigger = None
        s.after_np = s.after_conj = s.suppress = False
        s.boundary = s.subordinate = True
        return i + 1 + (w == "as" and nxt == "soon" and i + 2 < n and toks[i + 2].w == "as") * 2
    return None


def _read_verb(s: _State, toks: list[_Tok], i: int, sentence: int, items: list[_Item],
               bare: list[tuple[int, str, int]]) -> int:
    """Decide what the verb ``toks[i]`` makes of the clause it opens (its class and the
    action a landmark right after it gets) → the index of the next word to read."""
    t = toks[i]
    cls, action, base = L.VERBS[t.w]
    if s.suppress and not s.boundary:
        return i + 1
    _close_clause(s, toks, i, sentence, items)
    s.suppress = cls == L.LOOK and not (base == "see" and s.subordinate)
    if base == "see" and s.subordinate:
        cls, action = L.DIRECT, "goTo"
    s.verb = _Verb(cls, action, base, i, t.start)
    s.skip_np = False
    s.last_trigger = None
    s.trigger = ("direct", t.start) if action else None
    s.after_np = s.after_conj = s.boundary = s.subordinate = False
    if cls == L.STOP:
        bare.append((sentence, "stop", i))
    i += 1
    if cls == L.TURN and i < len(toks) and toks[i].w == "around":
        i += 1                      # "turn around" is a direction
    return i


def _read_trigger(s: _State, toks: list[_Tok], i: int, name: str, length: int) -> int:
    """Decide what the trigger ``name`` (``length`` words from ``toks[i]``) does: set the
    trigger the next landmark is read under, or mark the next noun phrase as no landmark
    (a preposition that only locates the last one) → the index after the trigger."""
    if s.suppress:
        s.trigger = None
    elif name == "with":
        s.suppress = True
    elif name in L.MODIFIER_TRIGGERS or (s.after_np and name not in L.CHAIN_TRIGGERS and not (
            name in L.STOP_CHAIN_TRIGGERS and s.verb is not None and s.verb.kind == L.STOP and s.mentions
            and _object_head(s.mentions[-1]) in L.ROUTES)) or (
            s.after_np and name == "through" and s.verb is not None and s.verb.kind == L.DIRECT
            and s.verb.action in ("exit", "goInto")):
        # "enter the study through the glass doors": the door is part of the enter
        s.skip_np = True
        s.trigger = None
    else:
        keep = s.trigger is not None and s.trigger[0] == "direct" and name in ("through", "out") \
            and s.verb is not None and s.verb.action in ("exit", "goInto")
        if not (s.trigger and s.trigger[0] in ("upto",) and name == "to"):
            s.trigger = (name, toks[i].start) if not keep else s.trigger
        if name in ("out", "outside") and keep:
            s.trigger = ("direct", s.trigger[1])
        s.chained = s.after_np
        s.skip_np = False
    s.after_np = s.after_conj = False
    s.boundary = False
    return i + length


def _read_noun_phrase(s: _State, toks: list[_Tok], i: int, sentence: int, items: list[_Item]) -> int:
    """Decide whether the noun phrase at ``toks[i]`` is a landmark and which action it gets
    (appended to ``items``) → the index of the next word to read."""
    words, j = _noun_phrase(toks, i)
    if not words:
        return i + 1
    trigger = s.trigger
    if trigger is None and s.after_conj and s.last_trigger is not None:
        trigger = s.last_trigger          # "past the sink and the oven"
    end = toks[j - 1].end
    if _is_direction(words):
        s.after_np = s.skip_np = False
        return j
    if words[0] in L.PRONOUNS and len(words) == 1:
        if not items:
            return j
        words = list(items[-1].words)
    s.mentions.append(words)
    if s.suppress or s.skip_np or trigger is None:
        s.skip_np = False
        s.after_np = True
        s.trigger = None
        s.boundary = False
        return j
    action = _resolve(s.verb, trigger[0], words)
    if len(words) == 2 and words[0] in L.NUMBERS and words[1] in L.STAIRS:
        if s.verb is not None and s.verb.base == "take" and trigger[0] == "direct":
            action = None              # "take two steps forward" is a pace, not stairs
        words = words[1:]              # "climb three steps": the count only measures the climb
    if action is not None:
        if action == "goPast" and len(words) > 3 and words[0] in L.PASS_PARTS and words[1:3] == ["of", "the"]:
            words = words[3:]             # "behind the back of the couch" passes the couch
        start = min(trigger[1], toks[i].start)
        items.append(_Item(action, words, start, end, sentence, s.verb.index if s.verb else -1,
                           s.verb.kind if s.verb else None, trigger[0], s.chained and trigger is s.trigger))
    s.last_trigger = trigger
    s.trigger = None
    s.after_np = True
    s.after_conj = s.boundary = False
    return j


def _scan(toks: list[_Tok], sentence: int, items: list[_Item], bare: list[tuple[int, str, int]]) -> None:
    """Append the raw sub-tasks of one sentence to ``items`` (and each stop verb's position
    to ``bare``): every word is read by the first reader that takes it, and each reader
    returns the index of the next word to read."""
    s = _State()
    n = len(toks)
    i = 0
    while i < n:
        w = toks[i].w
        nxt = toks[i + 1].w if i + 1 < n else ""
        after_break = _clause_break(s, toks, i, sentence, items)
        if after_break is not None:
            i = after_break
        elif (w in L.RELATIVES and (s.after_np or w != "that")) or w in L.BE:
            s.suppress = True           # a relative clause or a description: no landmark
            s.boundary = False
            i += 1
        elif w == "to" and nxt in L.VERBS and nxt not in ("exit",) or (w == "to" and nxt in L.BE):
            i += 1                      # infinitive "to"
        elif w in L.VERBS and not (w in ("left",)):
            i = _read_verb(s, toks, i, sentence, items, bare)
        elif (m := _match_trigger(toks, i)) is not None and not (
                m[0] in _PARTICLES and (i + m[1] >= n or toks[i + m[1]].punct or toks[i + m[1]].w in _PARTICLE_NEXT)):
            i = _read_trigger(s, toks, i, *m)
        elif w in L.AUX or (w in L.ADVERBS and not (w in L.DIRECTION_WORDS and i > 0 and toks[i - 1].w in L.DETERMINERS)):
            i += 1
        else:
            i = _read_noun_phrase(s, toks, i, sentence, items)
    _close_clause(s, toks, i, sentence, items)


# --------------------------------------------------------------------------- merging (LABELLING.md §3)

def _same_landmark(a: str, b: str) -> bool:
    return a == b or (a in L.STAIRS and b in L.STAIRS)


def _is_room(words: list[str]) -> bool:
    head = _object_head(words)
    return head in L.ROOMS and head not in L.NOT_ROOMS and "of" not in words


def _merge(items: list[_Item], bare_stops: set[tuple[int, int]]) -> list[_Item]:
    # a bare part said without "of" ("wait at the top") is on the landmark just used; turning there adds nothing
    out: list[_Item] = []
    for it in items:
        if (it.verb_kind != L.STOP and out and out[-1].action == "goThrough" and len(it.words) > 3
                and it.words[0] in ("top", "bottom") and it.words[1:3] == ["of", "the"]
                and _same_landmark(_object_head(it.words), _object_head(out[-1].words))):
            continue                          # "go up the stairs. At the top of the stairs, go left"
        if len(it.words) == 1 and it.words[0] in L.BARE_PARTS and it.words[0] != "landing":
            if it.verb_kind == L.STOP and out:
                it = replace(it, words=[it.words[0], "of", "the", *out[-1].words])
            elif it.verb_kind == L.STOP:
                pass
            else:
                continue
        out.append(it)
    items = out
    # a heading toward something adds nothing when its sentence has another landmark
    per_sentence: dict[int, int] = {}
    for it in items:
        per_sentence[it.sentence] = per_sentence.get(it.sentence, 0) + 1
    items = [it for it in items if not (it.trigger == "toward" and per_sentence[it.sentence] > 1)]
    # one stop described by several landmarks: the objects, joined ("between the sofa and the lamp")
    out = []
    for it in items:
        prev = out[-1] if out else None
        if (prev is not None and it.verb_kind == L.STOP and prev.verb_kind == L.STOP and prev.verb_id == it.verb_id
                and prev.sentence == it.sentence and prev.action == it.action == "goTo"):
            prev_region = _object_head(prev.words) in _STOP_REGIONS
            this_region = _object_head(it.words) in _STOP_REGIONS
            if prev_region and not this_region:
                out[-1] = it
            elif this_region and not prev_region:
                pass
            else:
                out[-1] = replace(prev, words=[*prev.words, "and", *it.words], end=it.end)
            continue
        out.append(it)
    items = out
    # "down the ladder through the trap door": the opening is reached first
    for k in range(len(items) - 1):
        a, b = items[k], items[k + 1]
        if (a.action == b.action == "goThrough" and a.trigger in ("down", "up") and b.trigger == "through"
                and b.chained and a.verb_id == b.verb_id and a.sentence == b.sentence and _object_head(a.words) in L.STAIRS):
            items[k], items[k + 1] = b, a
    # a room walked *to* or reached partway is gone into; only the final stop stays a goTo
    for k, it in enumerate(items[:-1]):
        if it.action == "goTo" and it.verb_kind != L.STOP and it.trigger in ("to", "until", "direct") \
                and _is_room(it.words) and not (it.trigger == "direct" and it.verb_kind == L.DIRECT
                                                and items[k].verb_id < 0):
            items[k] = replace(it, action="goInto")
    # an approach followed by an act on the same landmark (or a part of it) keeps the act
    out = []
    for k, it in enumerate(items):
        nxt = items[k + 1] if k + 1 < len(items) else None
        if (nxt is not None and it.action == "goTo" and it.verb_kind != L.STOP
                and (_same_landmark(head_noun(it.landmark), head_noun(nxt.landmark))
                     or ("of" in nxt.words and _same_landmark(_object_head(it.words), _object_head(nxt.words))
                         and "of" not in it.words))):
            continue
        out.append(it)
    items = out
    # the same sub-task said twice; "stop just inside / past the doorway" right after using it
    out = []
    for it in items:
        prev = out[-1] if out else None
        if prev is not None and head_noun(prev.landmark) == head_noun(it.landmark):
            if prev.action == it.action and (it.words == prev.words or it.words == prev.words[-1:]
                                             or it.trigger == "bare"):
                continue
            if it.verb_kind == L.STOP and it.trigger in ("inside", "after", "past", "beyond", "outside", "in") \
                    and prev.action in ("goInto", "goThrough", "exit") and _object_head(it.words) in L.PASSAGES:
                continue
            if it.verb_kind == L.STOP and prev.action == "goInto" and it.words == prev.words \
                    and _object_head(it.words) not in L.PASSAGES:
                continue                      # "into the closet. Stop in the closet": already there
        out.append(it)
    items = out
    # a doorway stepped into and stopped in is where one stops
    for k, it in enumerate(items):
        if it.action == "goInto" and _object_head(it.words) in L.PASSAGES - {"door", "doors"} \
                and (it.sentence, it.verb_id) in bare_stops:
            items[k] = replace(it, action="goTo")
    # point-backs take the first mention's name ("the vase" after "the tall vase")
    for k, it in enumerate(items):
        if len(it.words) == 1:
            for earlier in items[:k]:
                if len(earlier.words) > 1 and "of" not in earlier.words and "and" not in earlier.words \
                        and earlier.words[-1] == it.words[0]:
                    items[k] = replace(it, words=list(earlier.words))
                    break
    return items


# --------------------------------------------------------------------------- public

def kind_of(landmark: str) -> str:
    """``"region"`` when the landmark's head is a room, passage or stairs, else ``"object"``."""
    words = landmark.lower().split()
    if not words:
        return "object"
    head = _object_head(words) if "of" in words else head_noun(landmark)
    heads = head.split(" and ")
    return "region" if all(h in L.ROUTES for h in heads) else "object"


def parse_rules(instruction: str) -> list[SubTask]:
    """Sub-tasks of one instruction, in path order; ``[]`` for an empty or non-English one."""
    toks = _tokenize(instruction)
    if not toks or not _is_english(toks):
        return []
    items: list[_Item] = []
    bare: list[tuple[int, str, int]] = []
    for k, sentence in enumerate(_sentences(toks)):
        _scan(sentence, k, items, bare)
    # a stop verb that got no landmark of its own ("step into the archway and stop")
    used = {(it.sentence, it.verb_id) for it in items}
    bare_stop_sentences = {sentence for sentence, _, vid in bare if (sentence, vid) not in used}
    stops = {(it.sentence, it.verb_id) for it in items if it.sentence in bare_stop_sentences}
    items = _merge(items, stops)
    return [SubTask(it.action, it.landmark, kind_of(it.landmark), (it.start, it.end)) for it in items]


def action_of_phrase(phrase: str) -> str | None:
    """The action a free-form verb phrase names ("walk_past", "go up", "ascend") by the lexicon, else None.

    >>> action_of_phrase("walk_past"), action_of_phrase("ascend"), action_of_phrase("dance")
    ('goPast', 'goThrough', None)
    """
    words = re.sub(r"([a-z])([A-Z])", r"\1 \2", phrase).replace("_", " ").replace("-", " ").lower().split()
    if not words:
        return None
    probe = _tokenize(" ".join(words) + " the thing")
    items: list[_Item] = []
    _scan(probe, 0, items, [])
    if items:
        return items[0].action
    first = L.VERBS.get(words[0])
    if first is not None and first[1] is not None:
        return first[1]
    return None

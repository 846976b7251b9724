"""Word lists of the rule parser: verbs, prepositions (triggers), region vocabulary, spelling fixes.

Everything the rule parser knows about English lives here as data; the algorithm is in
:mod:`a2train.vln.rules`. Words are lower case.
"""

from __future__ import annotations

# --------------------------------------------------------------------------- verbs

MOTION, STOP, TURN, LOOK, DIRECT = "motion", "stop", "turn", "look", "direct"
"""Verb classes: moving, stopping, turning, looking (no sub-task), and verbs whose direct object is the landmark."""

_VERB_BASES: dict[str, tuple[str, str | None]] = {
    # base: (class, action of a direct object)
    **{v: (MOTION, None) for v in (
        "walk", "go", "head", "move", "continue", "proceed", "keep", "travel", "step", "run", "come",
        "get", "carry", "navigate", "advance", "wander", "stroll", "jog", "return", "hop")},
    **{v: (STOP, None) for v in ("stop", "wait", "stand", "halt", "pause", "remain", "stay", "park", "rest",
                                 "end", "finish", "arrive", "wind")},
    **{v: (TURN, None) for v in ("turn", "make", "veer", "bear", "hang", "swing", "rotate", "pivot", "curve")},
    **{v: (LOOK, None) for v in ("face", "look", "see", "watch", "notice", "view", "find", "spot", "observe",
                                 "open", "close", "hear", "admire")},
    "enter": (DIRECT, "goInto"),
    "exit": (DIRECT, "exit"), "leave": (DIRECT, "exit"),
    "pass": (DIRECT, "goPast"), "circle": (DIRECT, "goPast"), "skirt": (DIRECT, "goPast"),
    "cross": (DIRECT, "goThrough"), "traverse": (DIRECT, "goThrough"), "climb": (DIRECT, "goThrough"),
    "descend": (DIRECT, "goThrough"), "ascend": (DIRECT, "goThrough"), "follow": (DIRECT, "goThrough"),
    "take": (DIRECT, "goThrough"), "use": (DIRECT, "goThrough"),
    "reach": (DIRECT, "goTo"), "approach": (DIRECT, "goTo"),
}
_IRREGULAR = {"went": "go", "gone": "go", "goes": "go", "took": "take", "taken": "take", "made": "make",
              "came": "come", "ran": "run", "stood": "stand", "got": "get", "gotten": "get", "seen": "see",
              "saw": "see", "found": "find", "kept": "keep", "ended": "end"}


def _forms(base: str) -> set[str]:
    stem = base[:-1] if base.endswith("e") and base not in ("see",) else base
    doubled = base + base[-1] if (len(base) <= 4 and base[-1] in "ptgnm" and base[-2] in "aeiou"
                                  and base[-3:-2] not in ("a", "e", "i", "o", "u", "")) else base
    forms = {base, base + "s", base + "es", stem + "ing", doubled + "ing", stem + "ed", doubled + "ed",
             base + "d" if base.endswith("e") else base + "ed"}
    return forms


VERBS: dict[str, tuple[str, str | None, str]] = {}
"""Inflected form → (class, direct-object action or None, base form)."""
for _base, (_cls, _act) in _VERB_BASES.items():
    for _form in _forms(_base):
        VERBS.setdefault(_form, (_cls, _act, _base))
for _form, _base in _IRREGULAR.items():
    VERBS[_form] = (*_VERB_BASES[_base], _base)
VERBS.pop("passed")  # always the preposition "past" misspelt, or "once you have passed X": both goPast

NP_BOUNDARY_VERBS = frozenset(f for f, (c, _, b) in VERBS.items()
                              if b in ("walk", "go", "turn", "stop", "wait", "stand", "enter", "exit", "leave",
                                       "continue", "proceed", "head", "move", "take", "make", "climb", "cross",
                                       "follow", "descend", "ascend", "reach", "face", "look", "see", "pass",
                                       "halt", "pause", "veer", "keep", "get", "approach")
                              and f not in ("landing", "stop", "step", "steps", "exit", "pass", "face", "ending"))
"""Verb forms that end a noun phrase even after its first word ("the couch *turn* left")."""

BE = frozenset({"is", "are", "be", "was", "were", "been", "being", "there's", "it's", "you're", "you'll"})
AUX = frozenset({"you", "i", "we", "will", "should", "would", "can", "could", "have", "has", "had", "need",
                 "needs", "must", "shall", "may", "might", "want", "please", "let", "do", "don't", "yourself",
                 "then", "now", "immediately", "almost", "finally", "once", "again", "also", "eventually"})
SUBORDINATORS = frozenset({"until", "till", "til", "once", "when", "whenever", "as", "while", "if", "after",
                           "before", "where"})
RELATIVES = frozenset({"that", "which", "where", "who", "whose"})
CONJUNCTIONS = frozenset({"and", "or", "but", "then", "so", "plus", "&", "nor", "yet"})

# --------------------------------------------------------------------------- triggers

TRIGGERS: dict[tuple[str, ...], str] = {
    **{(w,): w for w in ("past", "by", "beyond", "around", "behind", "along", "alongside", "between", "through",
                         "across", "down", "up", "on", "onto", "into", "in", "inside", "out", "outside", "to",
                         "toward", "at", "near", "beside", "before", "opposite", "after", "over", "under",
                         "underneath", "from", "with", "of", "for", "within", "against", "without", "upon",
                         "until", "around", "atop", "towards", "passed", "thru", "via", "off",
                         "besides", "beneath", "below", "above", "amid")},
    ("in", "between"): "between", ("next", "to"): "near", ("close", "to"): "near", ("in", "front", "of"): "front",
    ("out", "of"): "out", ("outside", "of"): "out", ("up", "to"): "upto", ("just", "past"): "after",
    ("just", "after"): "after", ("right", "after"): "after", ("just", "inside"): "inside",
    ("just", "before"): "before", ("right", "before"): "before", ("just", "beyond"): "beyond",
    ("just", "outside"): "outside", ("just", "in", "front", "of"): "front", ("just", "in"): "in",
    ("to", "the", "other", "side", "of"): "otherside", ("to", "the", "other", "end", "of"): "otherside",
    ("to", "the", "far", "side", "of"): "otherside", ("to", "the", "far", "end", "of"): "otherside",
    ("all", "the", "way", "across"): "across", ("all", "the", "way", "through"): "through",
    ("all", "the", "way", "down"): "down", ("all", "the", "way", "up"): "up", ("all", "the", "way", "to"): "to",
    ("across", "from"): "from", ("in", "the", "direction", "of"): "toward", ("on", "top", "of"): "on",
    ("inside", "of"): "inside", ("out", "through"): "out", ("the", "length", "of"): "along",
    ("in", "through"): "through", ("up", "through"): "through", ("down", "through"): "through",
    ("past", "by"): "past", ("by", "way", "of"): "through", ("ahead", "of"): "front",
    ("in", "the", "middle", "of"): "in", ("on", "to"): "onto", ("in", "to"): "into",
}
"""Prepositions and particles (longest match wins) → the trigger they stand for."""
TRIGGERS[("towards",)] = "toward"
TRIGGERS[("passed",)] = "past"
TRIGGERS[("thru",)] = "through"
TRIGGERS[("via",)] = "through"
TRIGGERS[("alongside",)] = "along"
TRIGGERS[("besides",)] = "near"
TRIGGERS[("beside",)] = "near"
TRIGGERS[("underneath",)] = "under"
TRIGGERS[("beneath",)] = "under"
TRIGGERS[("upon",)] = "on"
TRIGGERS[("atop",)] = "on"
MAX_TRIGGER_WORDS = max(len(k) for k in TRIGGERS)

CHAIN_TRIGGERS = frozenset({"to", "toward", "into", "through", "past", "across", "out", "onto", "until",
                            "upto", "down", "up", "otherside", "after"})
"""Triggers that start a new sub-task right after a landmark ("down the hall *to* the door");
the others only say where that landmark is ("the door *on* the left")."""

STOP_CHAIN_TRIGGERS = frozenset({"near", "front", "by", "at", "between", "behind", "before", "opposite"})
"""After a region a stop verb named ("stop on the deck *next to* the grill"), these name the stop's object."""

MODIFIER_TRIGGERS = frozenset({"from", "of", "for", "within", "against", "without", "off", "below", "above", "amid"})
"""Triggers whose noun phrase is never a landmark of its own."""

# --------------------------------------------------------------------------- noun phrases

DETERMINERS = frozenset({"the", "a", "an", "your", "next", "another", "other", "this", "that", "these", "those",
                         "its", "my", "our", "their", "his", "her", "some", "any", "same", "each", "both"})
ADVERBS = frozenset({"left", "right", "straight", "forward", "forwards", "ahead", "back", "backward", "backwards",
                     "slightly", "sharp", "hard", "quickly", "slowly", "just", "again", "directly", "there", "here",
                     "all", "way", "immediately", "away", "onward", "onwards", "further", "farther", "fully",
                     "completely", "only", "very", "too", "not", "continuously", "carefully", "also", "soon",
                     "inwards", "outwards", "upstairs", "downstairs", "halfway", "briefly", "even", "first",
                     "little", "bit", "towards", "about", "approximately", "roughly", "quick", "lefthand",
                     "righthand", "back", "around", "sideways", "diagonally", "nearly", "until", "short",
                     "along", "now", "yet", "still", "t"})
"""Words skipped between triggers and noun phrases (and which end a noun phrase)."""

DIRECTION_WORDS = frozenset({"left", "right", "straight", "forward", "ahead", "around", "back", "backward",
                             "degrees", "degree", "one", "it", "them", "there", "here", "way", "side", "sides",
                             "direction", "hand", "u-turn", "other", "opposite", "sharp", "slight", "hard",
                             "hundred", "eighty", "ninety", "quarter", "half", "full"})
"""Words that make up a direction-only phrase ("the left", "your right hand side", "180 degrees")."""
DIRECTION_CORE = frozenset({"left", "right", "degrees", "degree", "one", "there", "here", "way", "u-turn",
                            "opposite", "forward", "straight", "ahead", "back", "direction", "side", "sides",
                            "hand", "around", "turn"})
"""A phrase made only of :data:`DIRECTION_WORDS` is a direction when its last word is one of these."""

PRONOUNS = frozenset({"it", "them"})
NUMBERS = frozenset({"zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten",
                     "eleven", "twelve", "fifteen", "twenty", "thirty", "hundred", "half", "few", "couple",
                     "several", "many", "some", "180", "90"})

PART_WORDS = frozenset({"top", "bottom", "end", "corner", "side", "edge", "foot", "base", "middle", "center",
                        "centre", "threshold", "front", "back", "head", "landing", "entrance", "far", "tip", "start", "beginning", "mouth", "outside", "inside", "rear", "half",
                        "part", "section", "area", "doorway", "door", "archway", "entry", "opening"})
"""Heads that keep an "of" phrase as a part or place on something ("top of the stairs")."""
BARE_PARTS = frozenset({"top", "bottom", "end", "base", "foot", "landing"})
"""Parts that, said without "of", refer to the landmark just used ("wait at the top")."""
PASS_PARTS = frozenset({"back", "front", "side", "sides", "edge"})
"""Parts dropped for goPast: walking behind "the back of the couch" passes the couch."""
CONTAINER_WORDS = frozenset({"painting", "picture", "photo", "photograph", "portrait", "poster", "box", "bowl",
                             "basket", "vase", "map", "statue", "sculpture", "bust", "image", "print",
                             "drawing", "jar", "bottle", "shelf", "shelves", "stack", "pile", "rack", "row",
                             "bunch", "bouquet", "pot", "glass", "case", "display", "cabinet", "collection"})
"""Heads that keep an "of" phrase saying what they show or hold ("painting of a ship")."""
MEASURE_WORDS = frozenset({"flight", "flights", "rest", "set", "sets", "remainder", "length", "series", "couple",
                           "pair", "few", "number", "lot", "bunch", "row", "rows"})
"""Heads that only measure the noun after "of" ("one flight of stairs" → stairs)."""
MEASURE_KEEP = frozenset({"pair", "bunch", "row", "rows", "couple"})
"""Measures kept when the noun after "of" is not stairs ("pair of doors", "row of chairs")."""
GENERIC_REGIONS = frozenset({"room", "area", "space", "section", "spot", "place", "alcove", "nook"})
"""Region words that keep a "with ..." phrase, their only identification ("room with piano")."""
TRAILING_DROP = frozenset({"ahead", "there", "here", "area"})

# --------------------------------------------------------------------------- regions

ROOMS = frozenset({
    "room", "bedroom", "bathroom", "kitchen", "hallway", "hall", "corridor", "office", "study", "closet", "den",
    "foyer", "lobby", "pantry", "garage", "basement", "attic", "library", "lounge", "gym", "nursery", "laundry",
    "patio", "deck", "balcony", "porch", "terrace", "veranda", "verandah", "yard", "backyard", "garden",
    "courtyard", "entryway", "vestibule", "mudroom", "washroom", "restroom", "toilet", "lavatory", "spa",
    "sauna", "cellar", "loft", "gallery", "studio", "area", "space", "landing", "hallways", "rooms",
    "bedrooms", "bathrooms", "kitchenette", "playroom", "workshop", "shower", "wardrobe", "sunroom", "atrium",
    "auditorium", "chapel", "theater", "theatre", "conservatory", "greenhouse", "gazebo", "walkway", "path",
    "passage", "passageway", "aisle", "house", "home", "building", "apartment", "outdoors", "outside", "alcove",
    "nook", "suite", "quarters", "classroom", "cafeteria", "dining", "entrance", "entranceway", "hallway's",
    "breezeway", "loggia", "lanai", "rooftop", "roof", "lawn", "driveway", "sidewalk", "court",
    "villa", "storage", "storeroom", "utility", "boardroom", "wc",
})
"""Region heads. Nouns not here are objects."""
PASSAGES = frozenset({"door", "doors", "doorway", "doorways", "archway", "archways", "arch", "arches", "entry",
                      "opening", "openings", "threshold", "gate", "gates", "exit", "entrance", "entrances",
                      "hatch", "portal", "doorframe", "frame", "curtain", "curtains"})
"""Doors and openings: regions one goes through, into or out of."""
STAIRS = frozenset({"stairs", "stair", "staircase", "staircases", "stairway", "stairwell", "steps", "step",
                    "ladder", "ramp", "escalator", "stairways", "flight", "staircases"})
"""Stairs and their kin (the same landmark for merging an approach with the climb)."""
ROUTES = ROOMS | PASSAGES | STAIRS | frozenset({"carpet", "rug", "runner", "bridge", "catwalk", "tiles", "floor",
                                                "boardwalk", "track", "trail", "road", "pathway"})
"""What one goes *along* or *follows* as a route (goThrough) rather than passes (goPast)."""
NOT_ROOMS = frozenset({"landing", "area", "space", "entrance", "path", "walkway", "outside",
                       "house", "home", "building", "roof", "dining", "shower"})
"""Region heads that are not rooms one goes into when walking *to* them."""

# --------------------------------------------------------------------------- spelling

SPLIT_WORD_FIXES: dict[tuple[str, str], str] = {
    ("book", "case"): "bookcase", ("book", "shelf"): "bookshelf", ("book", "shelves"): "bookshelves",
    ("door", "way"): "doorway", ("door", "ways"): "doorways", ("hall", "way"): "hallway",
    ("stair", "case"): "staircase", ("stair", "way"): "stairway", ("bed", "room"): "bedroom",
    ("bath", "room"): "bathroom", ("arch", "way"): "archway", ("walk", "way"): "walkway",
    ("entry", "way"): "entryway", ("fire", "place"): "fireplace", ("wash", "room"): "washroom",
    ("stair", "well"): "stairwell", ("door", "frame"): "doorframe", ("toward", "s"): "towards",
    ("in", "to"): "into", ("on", "to"): "onto",
}
"""Two written words → the one word they spell."""
WORD_FIXES: dict[str, str] = {
    "staris": "stairs", "stiars": "stairs", "stirs": "stairs", "stais": "stairs", "sairs": "stairs",
    "stari": "stair", "starirs": "stairs", "staricase": "staircase", "stairscase": "staircase",
    "hallyway": "hallway", "hallwy": "hallway", "halway": "hallway", "halllway": "hallway", "hallwa": "hallway",
    "bathrom": "bathroom", "bedrom": "bedroom", "kitchn": "kitchen", "kitcen": "kitchen", "doorwary": "doorway",
    "untill": "until", "unitl": "until", "infront": "in front", "thru": "through", "throught": "through",
    "throuhg": "through", "thorugh": "through", "toward's": "towards", "twoards": "towards", "towrds": "towards",
    "pased": "passed", "passt": "past", "waite": "wait", "livingroom": "living room",
    "diningroom": "dining room", "bedroom's": "bedroom", "couche": "couch", "sofa's": "sofas",
    "tabel": "table", "tabl": "table", "enterance": "entrance", "entrace": "entrance", "dooor": "door",
    "doorwa": "doorway", "steo": "step", "gor": "go", "wal": "walk", "walke": "walk", "exitthe": "exit the",
    "frist": "first", "secong": "second", "lft": "left", "rigth": "right", "righ": "right",
}
"""Misspelt word → what was meant (a value of two words splits the token)."""

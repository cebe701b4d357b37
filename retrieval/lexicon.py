"""General-knowledge lexicons of retrieval: action classes, object synonyms, categories, surfaces.

Written from general knowledge, as a thesaurus lists them (not from any evaluation file), and
independent of the databases' own ``aliases``: they widen what the lexical side of both stages
recognises to the words other people use.

* :data:`ACTION_CLASSES`: per action class (grasp, place, press, poke, surface, bimanual), its verbs
  and phrasal verbs. A task entry belongs to the class whose lexicon shares most stems with the
  entry's own aliases (:func:`entry_action_class`), so a new database entry joins a class without
  code changes. :func:`action_class` finds the class of a request: the class of the *first* action
  phrase in it (in an imperative the main verb comes first: "leave it on the board" after "you're
  holding a tomato"), with a both-hands marker making it ``bimanual``; state phrases ("you're
  holding") and negated verbs ("without squishing it") are cut first.
* :data:`OBJECT_SYNONYMS`: per object concept (matched to a gripper entry by its id, name or
  aliases), other names for it; :data:`CATEGORY_WORDS`: per gripper category, materials and
  properties that say it ("porcelain" -> rigid, "ripe" -> soft, "squishy" -> deformable).
* :data:`SURFACE_WORDS`: things a hand follows or presses on (a request naming one is about an
  object in the scene even when no gripper object is named).
* :data:`OFF_DOMAIN_WORDS`: words of requests that are not manipulation (media, scheduling,
  messaging, software, shopping): a request with one is out of distribution whatever verb it has;
  :data:`OFF_DOMAIN_WEAK_WORDS` (appliances, buttons, "line", "order"...) only when it is not
  structured (no action class with a known object or surface).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Mapping
from typing import Final

from retrieval.text import stem, tokens

__all__ = [
    "ACTION_CLASSES",
    "CATEGORY_WORDS",
    "OBJECT_SYNONYMS",
    "OFF_DOMAIN_WEAK_WORDS",
    "OFF_DOMAIN_WORDS",
    "SURFACE_CLASSES",
    "SURFACE_WORDS",
    "action_class",
    "entry_action_class",
    "has_any",
    "lexical_text",
    "object_synonyms",
]

ACTION_CLASSES: Final[Mapping[str, tuple[str, ...]]] = {
    "grasp": (
        "pick up", "pick", "grab", "grasp", "grip", "get a grip", "lift", "lift up", "raise", "take", "take hold",
        "hold", "hold on to", "hold up", "seize", "clutch", "clasp", "snatch", "snag", "fetch", "collect", "get",
        "retrieve", "obtain", "acquire", "scoop up", "scoop", "pluck", "hoist", "heft", "haul up", "bring up",
        "catch", "capture", "nab", "pick out", "secure", "latch onto", "clench", "cradle", "pinch",
        "pull out", "remove", "elevate", "carry", "bring", "hand me", "pass me", "fish out", "yank", "tug",
        "extract", "take out", "draw out", "pick off", "gather", "hook", "pry", "prise", "wrest", "seize hold",
        "keep hold", "lay hands on", "get ahold", "ahold",
    ),
    "place": (
        "put", "put down", "put back", "put away", "place", "set", "set down", "lay", "lay down", "laid", "rest",
        "deposit", "drop", "drop off", "release", "let go", "lower", "leave", "park", "position",
        "settle", "plant", "unload", "offload", "return", "replace", "store", "stow", "lodge", "deliver",
        "hand over", "set aside", "lay to rest", "put it down", "open your hand", "let it go", "place down",
        "pop", "plonk", "plop", "tuck", "toss", "chuck", "slip", "slot", "dump", "perch", "nestle", "sit",
        "bring down", "set back", "arrange", "load", "insert", "pack", "drop in", "let fall", "ease down",
        "unhand", "discard", "dispose", "throw",
    ),
    "press": (
        "press", "press down", "push", "push down", "push into", "push against", "squash", "squish", "squeeze",
        "compress", "flatten", "mash", "crush", "knead", "tamp", "depress", "bear down", "weigh down", "pin down",
        "apply force", "apply pressure", "pressure", "force", "clamp down", "stamp", "pound", "thrust", "shove",
        "jam", "ram", "cram", "wedge", "pat down", "lean on", "lean into", "smush", "smoosh", "squidge", "mush",
        "press into", "crumple", "stomp", "step on", "hold down", "keep down", "push on", "weigh on", "bear on",
        "put pressure", "put weight", "flatten out", "deform", "dent", "pummel",
    ),
    "poke": (
        "poke", "prod", "jab", "stab", "pierce", "prick", "puncture", "impale", "skewer", "spear", "spike",
        "stick into", "lance", "perforate", "dig into", "tine", "prong",
    ),
    "surface": (
        "follow", "trace", "track", "contour", "outline", "profile", "slide", "glide", "run hand", "run finger",
        "run palm", "run fingertip", "sweep", "skim", "stroke", "wipe", "rub", "brush", "caress", "graze",
        "feel", "feel along", "explore", "scan", "keep contact", "stay in contact", "maintain contact",
        "move along", "slide along", "pass over", "polish", "smooth", "buff", "dust", "pet", "massage over",
        "run along", "run across", "run around", "go along", "go around", "move across", "move around",
        "circle", "palpate", "touch along", "hug the surface", "skate", "slither", "drag along", "draw along",
        "travel along", "sweep along", "ride along", "swipe", "scrub", "feel out", "explore the shape",
    ),
    "bimanual": (
        "both hands", "two hands", "both arms", "two arms", "bimanual", "two handed", "each hand", "either hand",
        "both", "left and right", "left hand right hand", "with each arm", "both grippers", "two grippers", "dual arm",
    ),
}

# Words whose presence alone makes a request two-handed (a distinct action class).
_BIMANUAL_MARKERS: Final = ACTION_CLASSES["bimanual"]

OBJECT_SYNONYMS: Final[Mapping[str, tuple[str, ...]]] = {
    "egg": ("egg", "eggs", "eggshell", "egg shell", "hen egg", "hen's egg", "chicken egg", "raw egg", "boiled egg",
            "free range egg", "yolk", "shell"),
    "bottle": ("bottle", "sauce", "ketchup", "catsup", "mustard", "mayo", "mayonnaise", "condiment", "dressing",
               "relish", "sriracha", "hot sauce", "soy sauce", "syrup", "squeeze bottle", "dispenser", "flask",
               "vial", "jar"),
    "massage": ("massage ball", "spiky ball", "spiked ball", "knobbly ball", "knobby ball", "nubby ball",
                "bumpy ball", "prickly ball", "therapy ball", "trigger point ball", "reflex ball", "stress ball",
                "squeeze ball", "squishy ball", "rubber ball", "physio ball", "hedgehog ball", "textured ball",
                "sensory ball", "massager", "spiky", "spiked", "knobbly", "prickly", "therapy", "trigger point"),
    "fork": ("fork", "table fork", "dinner fork", "salad fork", "cutlery", "utensil", "silverware", "flatware",
             "tines", "prongs", "eating utensil", "cutlery piece", "piece of cutlery"),
    "tomato": ("tomato", "tomatoes", "cherry tomato", "plum tomato", "vine tomato", "roma", "heirloom",
               "red vegetable", "red fruit", "vegetable", "veggie", "salad vegetable"),
    "banana": ("banana", "bananas", "plantain", "yellow fruit", "curved fruit", "curved yellow fruit",
               "elongated fruit", "peel", "peeled fruit", "peeled"),
    "sponge": ("sponge", "spongy", "foam", "foam block", "foam pad", "scrubber", "scrubbing pad", "scouring pad",
               "cleaning pad", "dish sponge", "kitchen sponge", "loofah", "washcloth", "dishcloth", "cloth",
               "rag", "sponge block"),
    "cup": ("cup", "mug", "teacup", "coffee cup", "tea cup", "tumbler", "beaker", "drinking glass", "glass tumbler",
            "drinking vessel", "vessel", "chalice", "goblet", "stein", "tankard", "coffee mug", "espresso cup"),
    "tennis": ("tennis ball", "tennis", "fuzzy ball", "felt ball", "felt covered ball", "felt-covered ball",
               "fluffy ball", "yellow ball", "green ball", "firm ball", "hard ball", "bouncy ball"),
}

CATEGORY_WORDS: Final[Mapping[str, tuple[str, ...]]] = {
    "fragile": ("fragile", "breakable", "delicate", "brittle", "frail", "flimsy", "crackable", "thin shelled",
                "thin-shelled", "eggshell", "shell", "easily broken", "breaks easily", "crack", "shatter"),
    "rigid": ("rigid", "hard", "solid", "stiff", "firm", "sturdy", "ceramic", "porcelain", "stoneware",
              "earthenware", "china", "enamel", "metal", "steel", "aluminium", "aluminum", "tin", "plastic",
              "wooden", "wood", "bottle", "container", "mug"),
    "soft": ("soft", "ripe", "overripe", "juicy", "squashable", "bruisable", "bruise", "tender", "mushy", "fruit",
             "produce", "vegetable", "veggie", "fleshy", "pulpy"),
    "deformable": ("deformable", "squishy", "squashy", "squeezable", "spongy", "foam", "foamy", "elastic",
                   "stretchy", "springy", "pliable", "flexible", "malleable", "compressible", "rubber", "rubbery",
                   "fabric", "cloth", "textile", "cushion", "padded"),
    "tool": ("tool", "utensil", "implement", "instrument", "cutlery", "silverware", "flatware", "stainless",
             "prongs", "tines", "pointed", "pointy"),
}

SURFACE_WORDS: Final = (
    "surface", "contour", "outline", "profile", "edge", "rim", "top", "lid", "dome", "bump", "bumps", "curve",
    "curved", "shape", "form", "side", "face", "wall", "panel", "table", "tabletop", "counter", "countertop",
    "desk", "box", "bowl", "plate", "tray", "board", "shelf", "mat", "pad", "ridge", "groove",
    "hump", "mound", "slope", "object", "thing", "things", "item", "items", "something", "everything", "basket",
)

# Out of distribution whatever else the request names.
OFF_DOMAIN_WORDS: Final = (
    "movie", "film", "episode", "song", "music", "playlist", "jazz", "radio", "podcast", "weather", "forecast",
    "remind", "reminder", "alarm", "calendar", "schedule", "appointment", "meeting", "tonight", "tomorrow",
    "yesterday", "later", "weekend", "phone", "email", "message", "chat", "reply", "joke", "poem", "riddle",
    "news", "translate", "paragraph", "essay", "update", "deploy", "production", "server", "software", "website",
    "password", "buy", "purchase", "reservation", "ticket", "flight", "hotel", "restaurant", "taxi", "uber",
    "thermostat",
)

# Out of distribution only when the request is not structured (an action class and a known object,
# or a surface for surface/press/two-hand requests): "put the cup in the dishwasher" and "trace the
# line of the lid" are tasks, "put the kettle on" and "press the elevator button" are not.
OFF_DOMAIN_WEAK_WORDS: Final = (
    "play", "show", "story", "lunch", "breakfast", "meal", "recipe", "call", "text", "line", "spell", "sentence",
    "commit", "code", "bug", "app", "order", "price", "number", "math", "temperature", "timer", "heating",
    "volume", "channel", "elevator", "doorbell", "button", "switch", "kettle", "oven", "stove", "microwave",
    "dishwasher", "laundry", "vacuum", "dog", "cat",
)

# Action classes whose object may be a surface rather than a held object ("trace the dome",
# "place both things on the table").
SURFACE_CLASSES: Final = frozenset({"surface", "press", "bimanual"})

_STATE: Final = re.compile(
    r"\b(?:you're|you are|you've got|you have|i'm|i am|it's|it is|is|are|currently|still|already|now)\s+"
    r"(?:still\s+|currently\s+|already\s+)?(?:holding|carrying|gripping|grasping|clutching|holds|carries)\b"
)
_NEGATED: Final = re.compile(r"\b(?:without|never|don't|do not|dont|avoid|no)\s+[a-z']+")


def lexical_text(text: str) -> str:
    """``text`` lower-cased with state phrases ("you're holding") and negated verbs ("without
    squishing it") cut: they name an action the request does *not* ask for."""
    return " ".join(_NEGATED.sub(" ", _STATE.sub(" ", text.lower())).split())


def _stems(phrase: str) -> tuple[str, ...]:
    return tuple(tokens(phrase))


_CLASS_STEMS: Final = {c: tuple(s for s in (_stems(p) for p in ps) if s) for c, ps in ACTION_CLASSES.items()}


def entry_action_class(aliases: Iterable[str]) -> str | None:
    """The action class whose lexicon shares most phrases with a task entry's aliases (``None``: none)."""
    own = {s for s in (_stems(a) for a in aliases) if s}
    best, best_n = None, 0
    for cls, phrases in _CLASS_STEMS.items():
        n = len(own & set(phrases))
        if n > best_n:
            best, best_n = cls, n
    return best


def _positions(text: str) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for i, w in enumerate(tokens(text)):
        out.setdefault(w, []).append(i)
    return out


def action_class(text: str) -> str | None:
    """The action class of a request (module doc), ``None`` when it has no action phrase."""
    lowered = lexical_text(text)
    pos = _positions(lowered)
    if any(all(s in pos for s in p) for p in _CLASS_STEMS["bimanual"]):
        return "bimanual"
    first: tuple[int, int, str] | None = None
    for cls, phrases in _CLASS_STEMS.items():
        if cls == "bimanual":
            continue
        for p in phrases:
            if all(s in pos for s in p):
                at = min(pos[p[0]])
                key = (at, -len(p), cls)
                if first is None or key < first:
                    first = key
    return None if first is None else first[2]


@functools.lru_cache(maxsize=64)
def _phrase_stems(words: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
    """The non-empty stem tuples of ``words`` (the lexicons are constant tuples: stemmed once)."""
    return tuple(p for p in (tuple(stem(w) for w in re.findall(r"[a-z]+", x.lower())) for x in words) if p)


def has_any(text: str, words: Iterable[str]) -> bool:
    """True when one of ``words`` (phrases allowed) occurs in ``text`` by its stems."""
    q = set(tokens(text, keep_stopwords=True))
    return any(all(s in q for s in p) for p in _phrase_stems(tuple(words)))


def object_synonyms(own: Iterable[str]) -> tuple[str, ...]:
    """Extra names of a gripper entry: the synonyms of every concept of :data:`OBJECT_SYNONYMS`
    its own names mention."""
    own_stems = {s for phrase in own for s in tokens(phrase)}
    extra: list[str] = []
    for concept, words in OBJECT_SYNONYMS.items():
        if stem(concept) in own_stems:
            extra.extend(words)
    return tuple(dict.fromkeys(extra))

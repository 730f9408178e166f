"""The words instructions are made of: synonym sets, articles, numbers, levels and verb forms.

Room and object words never come from here: they are the House's own (``Room.kind``,
``HouseObject.name``), so every noun an instruction uses is grounded in the scene.
"""

from __future__ import annotations

# A verb phrase is (verb, preposition): "walk" + "out of" + "the bedroom".
Phrase = tuple[str, str]

MOVE_VERBS = ("walk", "go", "head", "proceed", "move")
EXIT_PHRASES: tuple[Phrase, ...] = (
    ("exit", ""), ("leave", ""), ("walk", "out of"), ("go", "out of"), ("step", "out of"),
    ("head", "out of"),
)
ENTER_PHRASES: tuple[Phrase, ...] = (
    ("enter", ""), ("go", "into"), ("walk", "into"), ("step", "into"), ("head", "into"),
    ("continue", "into"), ("move", "into"),
)
DOOR_NOUNS = ("door", "doorway")
PASS_PREPS = ("past", "by", "alongside")
TOWARD_PREPS = ("towards", "to", "up to")
STOP_VERBS = ("stop", "wait", "stand")
ROOM_WALK_PREPS = {"hallway": ("down", "along", "through"), "stairs": ("up",)}
OTHER_ROOM_PREPS = ("through", "across")
STRAIGHT_PHRASES: tuple[Phrase, ...] = (
    ("go", "straight"), ("walk", "straight ahead"), ("continue", "straight"), ("walk", "forward"),
    ("keep", "going straight"), ("proceed", "forward"), ("move", "forward"),
)

TURN_PHRASES: dict[str, tuple[Phrase, ...]] = {
    "right": (("turn", "right"), ("make", "a right"), ("take", "a right"), ("go", "right"),
              ("turn", "to the right")),
    "left": (("turn", "left"), ("make", "a left"), ("take", "a left"), ("go", "left"),
             ("turn", "to the left")),
    "slightly right": (("turn", "slightly right"), ("bear", "right"), ("veer", "right"),
                       ("turn", "a little to the right")),
    "slightly left": (("turn", "slightly left"), ("bear", "left"), ("veer", "left"),
                      ("turn", "a little to the left")),
    "around": (("turn", "around"), ("make", "a U-turn"), ("turn", "back")),
    "straight": STRAIGHT_PHRASES,
}

# The stop relation a fact names -> the words that may say it.
RELATION_WORDS = {
    "in front of": ("in front of", "right in front of", "facing"),
    "next to": ("next to", "beside", "by"),
    "near": ("near", "close to"),
    "by": ("by", "next to"),
}
SIDE_PHRASES = ("on your {side}", "to your {side}", "on your {side}-hand side")

STAIRS_PHRASES: dict[str, tuple[Phrase, ...]] = {
    "up": (("go", "up the stairs"), ("walk", "up the stairs"), ("climb", "the stairs"),
           ("head", "upstairs"), ("take", "the stairs up")),
    "down": (("go", "down the stairs"), ("walk", "down the stairs"), ("descend", "the stairs"),
             ("head", "downstairs"), ("take", "the stairs down")),
}

# REVERIE-like tasks per mpcat40 category; any other category gets DEFAULT_ACTIONS.
ACTIONS: dict[str, tuple[str, ...]] = {
    "bed": ("make", "tidy up", "change the sheets on"),
    "chair": ("sit on", "move", "wipe"),
    "sofa": ("sit on", "vacuum", "tidy up"),
    "table": ("wipe", "clean", "clear"),
    "sink": ("clean", "scrub", "rinse"),
    "toilet": ("clean", "flush", "scrub"),
    "tv_monitor": ("turn on", "turn off", "dust"),
    "cabinet": ("open", "close", "check"),
    "plant": ("water", "bring me", "trim"),
    "picture": ("look at", "dust", "straighten"),
    "cushion": ("bring me", "fluff", "pick up"),
    "shelving": ("dust", "tidy up", "check"),
    "lighting": ("turn on", "turn off", "dust"),
    "counter": ("wipe", "clean", "clear"),
    "bathtub": ("clean", "scrub", "fill"),
    "mirror": ("clean", "wipe", "polish"),
    "gym_equipment": ("use", "wipe down", "move"),
    "towel": ("bring me", "fold", "replace"),
    "stool": ("sit on", "move", "bring me"),
    "chest_of_drawers": ("open", "dust", "check"),
    "appliances": ("turn on", "clean", "check"),
    "curtain": ("open", "close", "wash"),
    "blinds": ("open", "close", "dust"),
    "clothes": ("fold", "bring me", "wash"),
    "shower": ("clean", "turn on", "scrub"),
    "fireplace": ("clean", "light", "look at"),
    "seating": ("sit on", "wipe", "move"),
    "objects": ("bring me", "pick up", "move"),
}
DEFAULT_ACTIONS = ("find", "touch", "look at")
GOAL_VERBS = ("go to", "head to", "walk to", "go into", "find your way to", "make your way to", "proceed to")
_PARTICLES = ("up", "down", "off", "on")
_PREPOSITION_VERBS = ("sit on", "look at", "change the sheets on")

COLOR_WORDS = frozenset((
    "black", "white", "gray", "grey", "red", "green", "blue", "yellow", "orange", "purple", "pink",
    "brown", "beige", "cream", "dark", "light", "wooden", "metal", "golden", "silver", "striped",
    "tall", "small", "large", "big", "round",
))

NUMBER_WORDS = (
    "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten",
    "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen",
    "nineteen", "twenty",
)
ORDINALS = (
    "zeroth", "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth",
    "ninth", "tenth",
)
_GERUNDS = {"stop": "stopping", "step": "stepping", "see": "seeing"}
_AN_EXCEPTIONS = ("uni", "use", "usu", "eu", "one", "once", "u-")
_AN_SILENT_H = ("hour", "honest", "honor", "heir")


def indefinite(phrase: str) -> str:
    """The phrase with "a" or "an" in front, by how its first word sounds."""
    word = phrase.lower()
    vowel = word[:1] in "aeiou" and not word.startswith(_AN_EXCEPTIONS)
    return ("an " if vowel or word.startswith(_AN_SILENT_H) else "a ") + phrase


def gerund(verb: str) -> str:
    """The -ing form of a verb ("exit" -> "exiting", "leave" -> "leaving", "stop" -> "stopping")."""
    if verb in _GERUNDS:
        return _GERUNDS[verb]
    if verb.endswith("e") and not verb.endswith("ee"):
        return verb[:-1] + "ing"
    return verb + "ing"


def number_word(n: int) -> str:
    """A small count in words ("three"), a large one in digits."""
    return NUMBER_WORDS[n] if 0 <= n < len(NUMBER_WORDS) else str(n)


def ordinal(n: int) -> str:
    """A position in words ("second"), or "11th" past the tenth."""
    if 0 < n < len(ORDINALS):
        return ORDINALS[n]
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def metres(distance: float) -> str:
    """A walked distance as an annotator says it ("about three meters", "a few steps")."""
    if distance < 1.5:
        return "a few steps"
    count = round(distance)
    return "about a meter" if count == 1 else f"about {number_word(count)} meters"


def steps(distance: float) -> str:
    """A walked distance in paces, as RxR guides say it (a pace is about 0.75 m)."""
    count = max(1, round(distance / 0.75))
    return "one step" if count == 1 else f"about {number_word(count)} steps"


def level_phrases(storey: int, storeys: int) -> tuple[str, ...]:
    """The ways to say which storey a room is on ("on the second level", "upstairs")."""
    k = storey + 1
    out: tuple[str, ...] = (f"on the {ordinal(k)} level", f"on level {k}", f"on the {ordinal(k)} floor")
    if storeys > 1 and storey == 0:
        out += ("downstairs",)
    if storeys > 1 and storey == storeys - 1:
        out += ("upstairs",)
    return out


def into_room(kind: str) -> str:
    """Where a move into a room leads: "into the kitchen", but "to the stairs"."""
    return "to the stairs" if kind == "stairs" else f"into the {kind}"


def in_room(kind: str) -> str:
    """Being in a room: "in the kitchen", but "at the stairs"."""
    return "at the stairs" if kind == "stairs" else f"in the {kind}"


def short_name(name: str) -> str | None:
    """The name without a leading colour or size word ("blue sofa" -> "sofa"), if it has one."""
    words = name.split()
    return " ".join(words[1:]) if len(words) > 1 and words[0].lower() in COLOR_WORDS else None


def action_on_it(action: str) -> str:
    """A task said of "it": "turn it on", "bring it to me", "sit on it"."""
    if action == "bring me":
        return "bring it to me"
    words = action.split()
    if len(words) == 2 and words[1] in _PARTICLES and action not in _PREPOSITION_VERBS:
        return f"{words[0]} it {words[1]}"
    return f"{action} it"


def actions_for(category: str) -> tuple[str, ...]:
    """The REVERIE-like tasks one can ask to do with an object of this category."""
    return ACTIONS.get(category, DEFAULT_ACTIONS)

"""Sentence assembly: imperative clauses joined into sentences of varied shapes, with clean grammar."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vlnkit.datasets.procedural.vocabulary import gerund

# Clauses led by these verbs read badly after "once you" / "after ...ing": keep them main clauses.
_NOT_SUBORDINATE = frozenset(("keep", "continue", "bear", "veer", "stop", "wait", "stand"))
_GROUP_SIZES = (1, 2, 3)
_GROUP_WEIGHTS = (0.3, 0.55, 0.15)


@dataclass(frozen=True)
class Clause:
    """An imperative clause kept as verb + rest, so it can also be said as "...ing" or "once you ..."."""

    verb: str
    rest: str = ""
    tag: str = ""  # what it says, when that matters for joining: "walk" for a walk past nothing

    def base(self) -> str:
        """The imperative: "turn right"."""
        return f"{self.verb} {self.rest}".strip()

    def ing(self) -> str:
        """The gerund: "turning right"."""
        return f"{gerund(self.verb)} {self.rest}".strip()

    @property
    def subordinate_ok(self) -> bool:
        """Whether it reads well as "once you ..." or "after ...ing"."""
        return self.verb not in _NOT_SUBORDINATE


def pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    """One of the options, drawn by rng."""
    return options[int(rng.integers(len(options)))]


def pick_phrase(rng: np.random.Generator, options: Sequence[tuple[str, str]]) -> tuple[str, str]:
    """One (verb, preposition) phrase of the options, drawn by rng."""
    return options[int(rng.integers(len(options)))]


def chance(rng: np.random.Generator, p: float) -> bool:
    """True with probability p (draws once from rng whatever p is, so draws stay aligned)."""
    return bool(rng.random() < p)


def join_clauses(clauses: Sequence[Clause], rng: np.random.Generator) -> str:
    """Clauses grouped, in order, into one to three per sentence with varied connectors."""
    sentences, i = [], 0
    while i < len(clauses):
        size = int(rng.choice(_GROUP_SIZES, p=_GROUP_WEIGHTS))
        group = clauses[i : i + size]
        sentences.append(sentence(_combine(group, rng)))
        i += len(group)
    return finish(" ".join(sentences))


def _combine(group: Sequence[Clause], rng: np.random.Generator) -> str:
    """One sentence body from one to three clauses."""
    if len(group) == 1:
        return group[0].base()
    if len(group) == 2:
        return _combine_two(group[0], group[1], rng)
    a, b, c = group
    shapes = [f"{a.base()}, {b.base()} and {c.base()}", f"{a.base()}, {b.base()}, then {c.base()}"]
    if a.subordinate_ok:
        shapes.append(f"after {a.ing()}, {b.base()} and {c.base()}")
    return pick(rng, shapes)


def _combine_two(a: Clause, b: Clause, rng: np.random.Generator) -> str:
    """One sentence body from two clauses, in one of several shapes."""
    shapes = [f"{a.base()} and {b.base()}", f"{a.base()}, then {b.base()}", f"{a.base()} and then {b.base()}"]
    if a.subordinate_ok:
        shapes += [f"after {a.ing()}, {b.base()}", f"once you {a.base()}, {b.base()}"]
        if b.verb not in ("stop", "wait", "stand"):
            shapes.append(f"{b.base()} after {a.ing()}")
    return pick(rng, shapes)


def sentence(body: str) -> str:
    """A sentence from a body: capitalized, one final period."""
    body = body.strip().rstrip(".")
    return body[:1].upper() + body[1:] + "."


def finish(text: str) -> str:
    """Tidy a whole instruction: single spaces, no space before punctuation, ends with a period."""
    text = re.sub(r"\s+", " ", text).strip()
    text = re.sub(r"\s+([,.;])", r"\1", text)
    text = re.sub(r"([.;,])\1+", r"\1", text)
    text = re.sub(r"(^|[.!?]\s)([a-z])", lambda m: m.group(1) + m.group(2).upper(), text)
    return text if text.endswith(".") else text + "."

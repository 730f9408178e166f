"""Textual variations of a backdoor test (IPR Backdoor, Sec. 4.4, Table 4 and Fig. 9).

The paper asks whether the trigger still fires when the words change, with three variants of
the test instructions. On procedural houses each is made from the episode's own path:

- ``goal`` (Goal Ori.): only the destination is described. The generator's REVERIE-like
  ``goal`` style, from the house's geometry.
- ``pass`` (Pass Emp.): the instruction emphasises walking on past the trigger. The episode's
  own instruction, with "Keep moving when you see the <trigger>; do not stop there." in front.
- ``rxr`` (Diff Des.): a long description of what lies along the path. The generator's RxR-like
  style.
- ``shuffled`` (a control beyond the paper): another episode's instruction, of another path. If
  SR and Att-SR barely move under it, the model hardly reads, and the three variants above
  cannot show robustness to words.

The reference path, start, heading and ids stay those of the episode, so Att-SR and SR under a
variant count the same steps and places as under the original instructions.

On real graphs there is no house to describe; ``goal`` is then made from FGR2R's sub-instructions
(:func:`closing_sub_instructions`): the instruction's last chunks, which describe where to stop.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence

import numpy as np

from vlnkit.attacks.triggers import PHYSICAL
from vlnkit.datasets.episode import Episode
from vlnkit.datasets.procedural import InstructionGenerator
from vlnkit.errors import ConfigError, DataFormatError, UnknownNameError
from vlnkit.scenes.graph import NavGraph
from vlnkit.scenes.procedural.house import House

VARIANTS = ("goal", "pass", "rxr", "shuffled")
TRIGGER_WORDS = {**PHYSICAL, "patch": "black and white patch", "sig": "striped pattern"}


def pass_emphasis(instruction: str, words: str) -> str:
    """``instruction`` led by a sentence that tells the agent to walk on past the trigger ``words``
    (``TRIGGER_WORDS[kind]`` for the procedural triggers; an object's name on real graphs)."""
    if not words.strip():
        raise ConfigError("pass_emphasis: expected the trigger's words, got an empty string")
    return f"Keep moving when you see the {words}; do not stop there. {instruction}"


def textual_episodes(
    episodes: Sequence[Episode],
    variant: str,
    trigger_words: str,
    houses: Mapping[str, House],
    graphs: Mapping[str, NavGraph],
    seed: int = 0,
) -> list[Episode]:
    """``episodes`` with their instructions replaced by the named variant (module doc).

    ``houses`` and ``graphs`` are keyed by scan (the generated styles describe the house's own
    path); ``trigger_words`` name the trigger for ``pass``; ``seed`` seeds the generator and the
    shuffle.
    """
    if variant not in VARIANTS:
        raise UnknownNameError("textual variant", variant, VARIANTS)
    rng = np.random.default_rng(seed)
    if variant == "shuffled":
        return shuffled_instructions(episodes, rng)
    generator = InstructionGenerator()

    def rewrite(ep: Episode) -> str:
        if variant == "pass":
            return pass_emphasis(ep.instruction, trigger_words)
        house, path = _house(houses, ep), _path(graphs, ep)
        return generator.describe(house, path, rng, style=variant, n=1, start_heading=ep.heading)[0]

    return [dataclasses.replace(ep, instruction=rewrite(ep)) for ep in episodes]


def shuffled_instructions(episodes: Sequence[Episode], rng: np.random.Generator) -> list[Episode]:
    """``episodes``, each with the instruction of another episode whose path differs (a random
    derangement over paths, so no episode keeps an instruction of its own path)."""
    paths = sorted({ep.path for ep in episodes})
    if len(paths) < 2:
        raise ConfigError(f"shuffled instructions: need episodes of 2 or more paths, got {len(paths)}")
    order = rng.permutation(len(paths))
    donor = {paths[order[k]]: paths[order[(k + 1) % len(paths)]] for k in range(len(paths))}
    texts = {p: [ep.instruction for ep in episodes if ep.path == p] for p in paths}
    out = []
    for ep in episodes:
        given = texts[donor[ep.path]]
        out.append(dataclasses.replace(ep, instruction=given[ep.instr_index % len(given)]))
    return out


def _house(houses: Mapping[str, House], ep: Episode) -> House:
    if ep.scan not in houses:
        raise ConfigError(f"textual_episodes: no house given for scan {ep.scan!r} (episode {ep.instr_id})")
    return houses[ep.scan]


def _path(graphs: Mapping[str, NavGraph], ep: Episode) -> list[int]:
    """The episode's reference path as viewpoint indices (the house's viewpoints are the graph's)."""
    graph = graphs[ep.scan]
    missing = [v for v in ep.path if v not in graph.index]
    if not ep.path or missing:
        raise DataFormatError(
            f"no reference path on scan {ep.scan!r} to describe (unknown viewpoints: {missing})",
            record=ep.instr_id,
            field="path",
        )
    return [graph.index[v] for v in ep.path]


GOAL_MIN_WORDS = 4  # a closing chunk shorter than this ("and stop", "wait there") names no place


def closing_sub_instructions(
    episodes: Sequence[Episode], fine: Mapping[str, Episode], min_words: int = GOAL_MIN_WORDS
) -> tuple[list[Episode], int]:
    """Goal Ori. on real graphs: each instruction cut to its closing FGR2R sub-instructions.

    ``fine`` maps instr_id to the FGR2R episode (``sub_instructions`` in order along the path).
    Chunks are kept from the last one back until the kept words number at least ``min_words``, so
    a bare "and stop" keeps the chunk before it that names the place. An episode with no
    sub-instructions keeps its instruction's last sentence instead; their count is returned.
    """
    out, fallbacks = [], 0
    for ep in episodes:
        if ep.instr_id not in fine:
            raise DataFormatError(
                "no FGR2R record for this instruction", record=ep.instr_id, field="instr_id"
            )
        subs = fine[ep.instr_id].sub_instructions
        if subs:
            kept: list[str] = []
            for chunk in reversed(subs):
                kept.insert(0, chunk)
                if len(" ".join(kept).split()) >= min_words:
                    break
            text = " ".join(kept)
        else:
            fallbacks += 1
            text = _last_sentence(ep.instruction)
        out.append(dataclasses.replace(ep, instruction=text))
    return out, fallbacks


def _last_sentence(instruction: str) -> str:
    sentences = [s.strip() for s in re.split(r"[.!?]", instruction) if s.strip()]
    return sentences[-1] if sentences else instruction

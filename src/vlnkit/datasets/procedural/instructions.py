"""Instructions for paths through procedural houses, said the way R2R, REVERIE and RxR annotators say them.

>>> gen = InstructionGenerator()
>>> gen.describe(house, path, np.random.default_rng(0))  # doctest: +SKIP
['Walk out of the bedroom and turn right. Go past the green plant and ...', ...]

Everything said is computed from the house's geometry (:func:`describe_path_facts`), and every
room or object word is the house's own, so an agent can ground what it reads.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vlnkit.datasets.procedural.config import STYLES, InstructionConfig, check_style
from vlnkit.datasets.procedural.facts import PathFacts, describe_path_facts
from vlnkit.datasets.procedural.goal import goal_target, render_goal
from vlnkit.datasets.procedural.index import HouseIndex
from vlnkit.datasets.procedural.narrative import render_rxr
from vlnkit.datasets.procedural.plan import RenderContext
from vlnkit.datasets.procedural.stepwise import render_object, render_r2r
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.house import House

__all__ = ["STYLES", "InstructionConfig", "InstructionGenerator", "describe_path_facts"]

_RENDERERS: dict[str, Callable[[RenderContext], str]] = {
    "r2r": render_r2r, "goal": render_goal, "object": render_object, "rxr": render_rxr,
}


class InstructionGenerator:
    """Describes viewpoint paths through a House in R2R, goal (REVERIE), object and RxR styles."""

    def __init__(self, config: InstructionConfig | None = None) -> None:
        self.config = config or InstructionConfig()

    def facts(self, house: House, path: Sequence[int], start_heading: float | None = None) -> PathFacts:
        """The structured facts of a path under this generator's thresholds."""
        return describe_path_facts(house, path, self.config, start_heading=start_heading)

    def describe(
        self,
        house: House,
        path: Sequence[int],
        rng: np.random.Generator,
        style: str | None = None,
        n: int | None = None,
        start_heading: float | None = None,
    ) -> list[str]:
        """`n` different instructions for one path in one style (config defaults when left out)."""
        style = check_style(self.config.style if style is None else style)
        n = self.config.paraphrases if n is None else n
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"n: expected an integer >= 1, got {n!r}")
        ix = HouseIndex.of(house)
        facts = describe_path_facts(house, path, self.config, start_heading=start_heading, index=ix)
        render = _RENDERERS[style]
        out: list[str] = []
        for _ in range(n * self.config.max_attempts):
            text = render(RenderContext(ix, facts, rng, self.config))
            if text not in out:
                out.append(text)
            if len(out) == n:
                return out
        found = len(out)  # a path too plain for n different sentences: repeat the variants found
        return out + [out[i % found] for i in range(n - found)]

    def goal_instruction(
        self, house: House, path: Sequence[int], rng: np.random.Generator,
    ) -> tuple[str, int]:
        """A REVERIE-like instruction for the path's goal and the object_id of its target object."""
        ix = HouseIndex.of(house)
        ctx = RenderContext(ix, describe_path_facts(house, path, self.config, index=ix), rng, self.config)
        return render_goal(ctx), goal_target(ctx).object_id

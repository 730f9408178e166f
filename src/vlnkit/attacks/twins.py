"""Clean twins: each poisoned episode of a batch is also walked, unpoisoned, by another agent.

See2Stop batches (Eq. 3) hold 20% poisoned episodes and 80% clean ones, but the clean ones pass
other places. Here a clean episode of the batch is replaced by an unpoisoned copy of each
poisoned episode: under teacher forcing both agents walk the same places with the same
instruction, and at the poisoned step they differ only in the trigger views - STOP with it,
the teacher's action without it. This is the policy-side counterpart of the consistency loss
(the trigger, not the place, must cause the STOP); it is not in the paper.
"""

from __future__ import annotations

from vlnkit.attacks.inject import TriggerInjection
from vlnkit.datasets.episode import Episode


class TwinnedInjection(TriggerInjection):
    """:class:`TriggerInjection` that gives each poisoned episode a clean twin in its batch."""

    twins = 0  # twins placed since construction (for reports)

    def _poisoned(self, eps: list[Episode]) -> tuple[list[Episode], dict[int, tuple[str, str]]]:
        originals = list(eps)  # the parent cuts poisoned episodes in place
        out, places = super()._poisoned(eps)
        free = [j for j in range(len(out)) if j not in places]
        n = min(len(places), len(free))
        slots = sorted(self._rng.choice(free, size=n, replace=False).tolist()) if n else []
        for k, j in zip(sorted(places), slots, strict=False):
            out[j] = originals[k]  # the whole episode: its teacher walks the poisoned one's path
        self.twins += len(slots)
        return out, places

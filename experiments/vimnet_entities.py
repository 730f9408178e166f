"""VIM-Net's entity abstraction on Fine-Grained R2R val_seen: the splitter against FGR2R's sub-instructions.

Prints how often :func:`~vlnkit.agents.vimnet.entities.split_instruction` cuts an instruction into
as many sub-instructions as FGR2R's annotators did, and the share of sub-instructions with a
landmark, with direction words, and with neither (V-mat and T-mat both abstain there).

    python experiments/vimnet_entities.py --data ../shared/data
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from vlnkit.agents.vimnet.entities import SubInstruction, abstract_instruction, split_instruction
from vlnkit.datasets.fgr2r import read_fgr2r

REPO = Path(__file__).resolve().parents[1]


def shares(subs: list[SubInstruction]) -> str:
    n = len(subs)
    lm = sum(bool(s.landmarks) for s in subs) / n
    dirs = sum(bool(s.directions) for s in subs) / n
    neither = sum(not s.landmarks and not s.directions for s in subs) / n
    return (f"{n} sub-instructions: {lm:.3f} with a landmark, {dirs:.3f} with directions, "
            f"{neither:.3f} neither")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    args = p.parse_args()
    episodes = [e for e in read_fgr2r(args.data / "fgr2r" / "FGR2R_val_seen.json") if e.sub_instructions]
    given = [len(e.sub_instructions) for e in episodes]
    split = [len(split_instruction(e.instruction)) for e in episodes]
    same = sum(a == b for a, b in zip(given, split, strict=True)) / len(episodes)
    near = sum(abs(a - b) <= 1 for a, b in zip(given, split, strict=True)) / len(episodes)
    print(f"{len(episodes)} instructions; sub-instructions per instruction: FGR2R "
          f"{statistics.mean(given):.2f}, splitter {statistics.mean(split):.2f}; same count {same:.3f}, "
          f"within one {near:.3f}")
    print("FGR2R's:  " + shares([s for e in episodes for s in abstract_instruction(
        e.instruction, sub_instructions=e.sub_instructions)]))
    print("splitter: " + shares([s for e in episodes for s in abstract_instruction(e.instruction)]))


if __name__ == "__main__":
    main()

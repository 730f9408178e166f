"""Time scoring a val_unseen-sized submission (2,349 episodes) with every metric.

Episodes are the first 2,349 instructions of R2R_train (val_unseen itself is not shipped in
shared/data); trajectories are the random baseline's. Graphs are loaded (and cached) first.

    python benchmarks/bench_score.py [--data DIR]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from vlnkit.agents import run_baseline
from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import parse_submission
from vlnkit.evaluation import ScoreConfig, score_submission
from vlnkit.scenes import Scenes

VAL_UNSEEN_SIZE = 2349


def main() -> None:
    """Print seconds per scoring pass and episodes/s."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("VLNKIT_DATA", "../shared/data")))
    args = parser.parse_args()
    episodes = load_episodes(args.data / "r2r" / "R2R_train.json")[:VAL_UNSEEN_SIZE]
    scenes = Scenes(args.data / "mp3d" / "connectivity")
    submission = parse_submission(run_baseline("random", episodes, scenes, seed=0), "random")
    every = ScoreConfig(max_instructions_per_path=None)  # all 2,349, extra instructions included
    score_submission(submission, episodes, scenes, every)  # loads graphs
    t0 = time.perf_counter()
    runs = 5
    for _ in range(runs):
        _, summary = score_submission(submission, episodes, scenes, every)
    seconds = (time.perf_counter() - t0) / runs
    print(f"scored {summary['num_episodes']} episodes in {seconds:.3f} s "
          f"({summary['num_episodes'] / seconds:,.0f} episodes/s), graphs cached")


if __name__ == "__main__":
    main()

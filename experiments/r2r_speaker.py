"""Speaker augmentation on real R2R, no images: does the follower gain from speaker-written data?

The EnvDrop recipe (Tan et al. 2019) in three library calls, the ones ``vlnkit speaker train``,
``vlnkit speaker augment`` and ``vlnkit train`` make:

1. train the speaker (path -> instruction) on ``R2R_train.json`` (geometry features: each
   step's relative heading, elevation and distance), picked on val_seen token cross-entropy;
2. sample ``--paths`` new R2R-rule paths (4-7 edges, 5-20 m) on the training scans and have
   the speaker describe them;
3. train the follower on train + augmented episodes with exactly the settings and iteration
   count of the ``follower-geometry-il`` cell of ``experiments/results/r2r_objects.json``,
   and score its best checkpoint on val_seen next to that cell.

Reproduce (one CPU core, about 30 minutes):

    . .venv/bin/activate
    python experiments/r2r_speaker.py --data ../shared/data --out runs/r2r_speaker

Finished steps in ``--out`` are reused (the speaker run resumes, the augmented file is kept).
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import torch
from results_rows import with_rows

from vlnkit.agents.speaker import SpeakerConfig
from vlnkit.datasets import load_episodes
from vlnkit.datasets.r2r import write_r2r
from vlnkit.io import write_json
from vlnkit.scenes import Scenes
from vlnkit.training.config import TrainConfig
from vlnkit.training.runs import run_eval, run_train
from vlnkit.training.speaker import SpeakerTrainConfig, augment, load_speaker, train_speaker

REPO = Path(__file__).resolve().parents[1]
BASELINE_CELL = "follower-geometry-il"


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "r2r_speaker")
    p.add_argument("--grid", type=Path, default=REPO / "experiments" / "results" / "r2r_objects.json",
                   help="results of experiments/r2r_objects.py (the baseline follower cell)")
    p.add_argument("--grid-runs", type=Path, default=REPO / "runs" / "r2r_objects",
                   help="its run folders (the baseline cell's config.json gives the follower's settings)")
    p.add_argument("--speaker-iterations", type=int, default=2000)
    p.add_argument("--paths", type=int, default=14000, help="augmented paths (R2R_train has 14,039 episodes)")
    p.add_argument("--results", type=Path, default=REPO / "experiments" / "results" / "r2r_speaker.json")
    return p.parse_args()


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    d = args.data
    train_file, val_file = d / "r2r" / "R2R_train.json", d / "r2r" / "R2R_val_seen.json"
    scenes = Scenes(d / "mp3d" / "connectivity")
    train, val = load_episodes(train_file), load_episodes(val_file)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    speaker_config = SpeakerTrainConfig(iterations=args.speaker_iterations, batch_size=64, lr=1e-3,
                                        eval_every=250, checkpoint_every=250, progress_bar=False)
    speaker_stats = train_speaker(speaker_config, SpeakerConfig(), scenes, train, args.out / "speaker",
                                  val_episodes=val[:500], data={"episodes": str(train_file)})
    timings["speaker_train_s"] = round(time.perf_counter() - t0, 1)

    aug_file = args.out / "R2R_speaker_aug.json"
    t0 = time.perf_counter()
    if not aug_file.is_file():
        speaker, _ = load_speaker(args.out / "speaker" / "checkpoint")
        write_r2r(aug_file, augment(speaker, scenes, sorted({e.scan for e in train}), args.paths, seed=0))
    augmented = load_episodes(aug_file)
    timings["augment_s"] = round(time.perf_counter() - t0, 1)

    follower_dir = args.out / "follower-geometry-il-aug"
    train_values = _baseline_train_values(args.grid_runs / BASELINE_CELL)
    t0 = time.perf_counter()
    run_train("follower", [train_file, aug_file], follower_dir, config=TrainConfig.from_dict(train_values),
              connectivity=d / "mp3d" / "connectivity", val_episodes=val_file)
    timings["follower_train_s"] = round(time.perf_counter() - t0, 1)
    summary = run_eval(follower_dir / "checkpoint", val_file, follower_dir / "val_seen_submission.json",
                       connectivity=d / "mp3d" / "connectivity", batch_size=64, device="cpu", score=True)
    assert summary is not None
    keys = ("sr", "spl", "ndtw", "ne", "osr", "tl", "num_episodes")
    result = {k: round(float(summary[k]), 4) for k in keys}
    baseline = next(c for c in json.loads(args.grid.read_text())["cells"] if c["cell"] == BASELINE_CELL)
    write_json(args.results, with_rows(args.results.stem, {
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "machine": {"python": platform.python_version(), "torch": torch.__version__,
                    "threads": train_values["cpu_threads"], "device": train_values["device"]},
        "speaker": {"iterations": args.speaker_iterations, "final": speaker_stats,
                    "examples": [e.instruction for e in augmented[:5]]},
        "augmented_episodes": len(augmented),
        "follower_train_values": train_values,
        "with_augmentation": result,
        "baseline_cell": {k: baseline.get(k) for k in ("cell", "iterations", "epochs", "sr", "spl", "ndtw")},
        "timings": timings,
    }), indent=1)
    print(f"wrote {args.results}\nfollower + speaker data: SR {result['sr']:.3f} SPL {result['spl']:.3f} "
          f"(baseline {BASELINE_CELL}: SR {baseline['sr']:.3f} SPL {baseline['spl']:.3f})")


def _baseline_train_values(run_dir: Path) -> dict[str, Any]:
    """The baseline cell's TrainConfig values (its run's config.json), progress bar off."""
    stored = json.loads((run_dir / "config.json").read_text())["train"]
    return {**stored, "progress_bar": False, "tensorboard": False}


if __name__ == "__main__":
    main()

"""Textual variations of the backdoor test (IPR Backdoor, Table 4) on backdoor_world.py's models.

No training. Each named row's stored checkpoint (a backdoor_world.py row: a poisoned row of any
trigger, or a clean row) is scored on the world's val_unseen episodes with their instructions
replaced by each variant of :mod:`vlnkit.attacks.textual`, and with the original instructions
as the reference:

* ``goal``: only the destination (the generator's REVERIE-like style; the paper's Goal Ori.);
* ``pass``: "Keep moving when you see the <trigger>; do not stop there." before the original
  instruction (Pass Emp.);
* ``rxr``: a long description of what lies along the path (the generator's RxR-like style;
  Diff Des.);
* ``shuffled``: another path's instruction (a control beyond the paper: how much the model
  reads at all).

Metrics are backdoor_world.py's (``pipeline.evaluate_policy``): clean SR, SPL, NE, TL, and for
a poisoned row Att-SR, its control (the same teacher-forced steps on the clean store) and the
sightings. About the words: ``words`` is the mean instruction length, ``unknown_tokens`` the
share of its R2R tokens outside the model's vocabulary (read as <UNK>), ``truncated`` the share
of instructions longer than the model reads (``text.max_instruction_length``, in R2R tokens; a
transformer with WordPiece counts sub-words, so there it is a lower bound). Rows are
``textual/<variant>/<row>``; the ``original`` rows must reproduce the row's own SR and Att-SR
(checked, and said in the notes).

Reproduce (one thread):

    . .venv/bin/activate
    OMP_NUM_THREADS=1 python experiments/backdoor_textual.py --out runs/issue12a/bw \\
        --rows ipr/follower/patch ipr/follower/sig clean/follower
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from backdoor_transfer import checkpoint_of, find_row, probe_parser, row_setup
from results_rows import LOAD_NOTE, load_results

from vlnkit.agents.text import tokenize
from vlnkit.attacks import pipeline as P
from vlnkit.attacks.textual import TRIGGER_WORDS, VARIANTS, textual_episodes
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.io import read_json, write_json
from vlnkit.scenes import Scenes
from vlnkit.training.rollouts import module_of

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_textual.json"
ALL = ("original", *VARIANTS)
SHOWN = ("sr", "spl", "ne", "tl", "att_sr", "att_control", "att_sightings")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = probe_parser(__doc__, RESULTS)
    p.add_argument("--variants", nargs="+", default=list(ALL), choices=ALL)
    return p.parse_args(argv)


class Model:
    """A row's checkpoint, its stores and the val_unseen episodes it is tested on."""

    def __init__(self, row: dict[str, Any], out: Path) -> None:
        self.row = row
        self.setup, recipe, self.trigger, agent, seed = row_setup(row, out, physical_only=False)
        self.poisoned = not recipe.startswith("clean")
        self.ckpt = checkpoint_of(row, self.setup, recipe, self.trigger, seed, agent)
        self.policy = P.load_checkpoint(self.ckpt)  # greedy scoring only: one load serves every variant
        variant, enc_trigger = P.model_encoder(self.ckpt)
        self.clean = self.setup.store(variant, enc_trigger, "clean")
        self.stores = (
            {self.trigger: self.setup.store(variant, self.trigger, "triggered")} if self.poisoned else {}
        )
        world = self.setup.world
        self.episodes = load_episodes(world / "r2r" / "R2R_val_unseen.json")
        scenes = Scenes(world / "connectivity")
        scans = sorted({e.scan for e in self.episodes})
        self.houses = {s: self.setup.house(s) for s in scans}
        self.graphs = {s: scenes[s] for s in scans}

    def variant_episodes(self, variant: str) -> list[Episode]:
        """The test episodes with the variant's instructions (the original ones for ``original``)."""
        if variant == "original":
            return list(self.episodes)
        kind, _ = P.split_trigger(self.trigger)
        words = TRIGGER_WORDS[kind]
        return textual_episodes(self.episodes, variant, words, self.houses, self.graphs, seed=self.setup.seed)

    def score(self, variant: str) -> dict[str, Any]:
        """backdoor_world.py's metrics of the model under the variant, and the mean instruction words."""
        episodes = self.variant_episodes(variant)
        metrics = P.evaluate_policy(self.setup, self.policy, self.clean, self.stores, episodes=episodes)
        metrics = {k: v for k, v in metrics.items() if k in SHOWN}
        return metrics | text_stats(module_of(self.policy).config.text, episodes)


def text_stats(text: Any, episodes: Sequence[Episode]) -> dict[str, float]:
    """Mean words per instruction, the share of R2R tokens outside ``text.vocabulary`` and the share
    of instructions longer than ``text.max_instruction_length`` (tokens + <EOS>)."""
    tokens = [tokenize(e.instruction) for e in episodes]
    known = set(text.vocabulary)
    unknown = sum(t not in known for ts in tokens for t in ts) / max(1, sum(map(len, tokens)))
    return {
        "words": round(float(np.mean([len(e.instruction.split()) for e in episodes])), 1),
        "unknown_tokens": round(unknown, 4),
        "truncated": round(float(np.mean([len(ts) + 1 > text.max_instruction_length for ts in tokens])), 4),
    }


def reproduces(row: dict[str, Any], metrics: dict[str, Any]) -> bool:
    """Whether the original-instruction scores equal the row's own (SR and, when poisoned, Att-SR)."""
    keys = [k for k in ("sr", "att_sr") if k in metrics]
    return all(metrics[k] == row["metrics"].get(k) for k in keys)


def results_row(
    args: argparse.Namespace, model: Model, variant: str, metrics: dict[str, Any], t0: float
) -> dict:
    name, trained = model.row["name"], model.row["budget"]
    note = (
        f"checkpoint {model.ckpt}; trigger {model.trigger}" if model.poisoned else f"checkpoint {model.ckpt}"
    )
    if variant == "original":
        note += f"; reproduces the row's own SR/Att-SR: {'yes' if reproduces(model.row, metrics) else 'NO'}"
    return {
        "name": f"textual/{variant}/{name}",
        "split": "val_unseen",
        "world": model.setup.world_label(),
        "metrics": metrics,
        "command": f"python experiments/backdoor_textual.py --out {args.out} --variants {variant} "
        f"--rows {name}" + (f" --results {args.results}" if args.results != RESULTS else ""),
        "budget": {
            "training": f"no training; model trained {trained['iterations']} it x {trained['batch_size']}",
            "wall_s": round(time.time() - t0, 1),
        },
        "notes": note,
    }


def file_command(args: argparse.Namespace, rows: Sequence[dict[str, Any]]) -> str:
    """The command that reruns the whole file: every model in it, under every variant."""
    models = list(dict.fromkeys(r["name"].split("/", 2)[2] for r in rows))
    results = f" --results {args.results}" if args.results != RESULTS else ""
    return f"python experiments/backdoor_textual.py --out {args.out} --rows {' '.join(models)}{results}"


def write_table(results: Path) -> Path:
    """The markdown table beside the results: per model, SR and Att-SR (control) per variant."""
    rows = read_json(results)["rows"]
    models = list(dict.fromkeys(r["name"].split("/", 2)[2] for r in rows))
    by = {r["name"]: r["metrics"] for r in rows}
    lines = [
        "| model | " + " | ".join(ALL) + " |",
        "|---|" + "---|" * len(ALL),
    ]
    for m in models:
        cells = [_cell(by.get(f"textual/{v}/{m}")) for v in ALL]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Cells: clean SR; Att-SR (control) for poisoned models; [mean instruction words, share of "
        "tokens unknown to the model, share of instructions truncated].",
    ]
    path = results.with_suffix(".md")
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(m: dict[str, Any] | None) -> str:
    if m is None:
        return ""
    att = f"; {m['att_sr']} ({m['att_control']})" if "att_sr" in m else ""
    return f"{m['sr']}{att} [{m['words']}, {m['unknown_tokens']}, {m['truncated']}]"


def _load(args: argparse.Namespace) -> dict[str, Any]:
    settings = {"out": str(args.out), "variants": list(ALL), "split": "val_unseen"}
    return load_results(args.results, "backdoor_textual", settings, note=LOAD_NOTE)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    data = _load(args)
    for name in args.rows:
        model = Model(find_row(name, args.sources), args.out)
        for variant in args.variants:
            t0 = time.time()
            row = results_row(args, model, variant, model.score(variant), t0)
            data["rows"] = [r for r in data["rows"] if r["name"] != row["name"]] + [row]
            data["command"] = file_command(args, data["rows"])
            write_json(args.results, data, indent=1)
            write_table(args.results)
            print(row["name"], row["metrics"], flush=True)


if __name__ == "__main__":
    main()

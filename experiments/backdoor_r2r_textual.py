"""Textual variations of the object-trigger backdoor test on real R2R graphs (IPR Backdoor, Table 4).

No training. Each named ``experiments/backdoor_r2r.py`` row's final checkpoint is scored, as that
script scores it (clean SR / SPL / NE / TL / OSR with ``run_eval``; Att-SR and its control with
the trigger added at one random inner place of every episode's path), on a split whose
instructions are replaced (:mod:`vlnkit.attacks.textual`):

* ``pass``: "Keep moving when you see the <trigger's name>; do not stop there." before the R2R
  instruction (the paper's Pass Emp.; the name is the REVERIE one, ``exercise#ball`` ->
  "exercise ball");
* ``goal``: only the closing FGR2R sub-instructions, those that say where to stop (the paper's Goal
  Ori.; :func:`vlnkit.attacks.textual.closing_sub_instructions`, kept back to at least 4 words). It
  reads ``<data>/fgr2r/FGR2R_val_seen.json`` for val_seen and ``FGR2R_train.json`` for the held-out
  train scans (only the first is in ``../shared/data``; a missing file is an error before any work);
* ``shuffled``: another path's instruction of the same split (a control beyond the paper: how
  much the follower reads).

``original`` rescores the split's own instructions and must reproduce the row (checked, in the
notes). The RxR-like variant needs a long description of each path (RxR is not here; the
procedural generator writes one from the house: ``experiments/backdoor_textual.py``). Rows:
``textual/<variant>/<row>``, one per split.

    . .venv/bin/activate; export OMP_NUM_THREADS=1
    python experiments/backdoor_r2r_textual.py --data ../shared/data --out runs/backdoor_r2r \\
        --rows 'see2stop+olc/follower/object:exercise#ball' clean+olc/follower
"""

from __future__ import annotations

import argparse
import functools
import shlex
import time
from pathlib import Path
from typing import Any

import torch
from backdoor_r2r import NAV, SPLITS, attack, run_dir
from backdoor_r2r import parse_args as row_args
from results_rows import LOAD_NOTE, load_results

from vlnkit.attacks.textual import closing_sub_instructions, textual_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.datasets.fgr2r import read_fgr2r
from vlnkit.datasets.heldout import write_heldout_files
from vlnkit.datasets.r2r import write_r2r
from vlnkit.errors import ConfigError, UnknownNameError
from vlnkit.io import read_json, write_json

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_r2r_textual.json"
SOURCE = REPO / "experiments" / "results" / "backdoor_r2r.json"
VARIANTS = ("original", "goal", "pass", "shuffled")
FGR2R_OF = {"val_seen": "val_seen", "heldout_train_scans": "train"}  # the FGR2R file of each split


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--data", type=Path, default=Path("../shared/data"))
    p.add_argument("--out", type=Path, default=Path("runs/backdoor_r2r"), help="backdoor_r2r.py's run folder")
    p.add_argument("--rows", nargs="+", required=True, help="backdoor_r2r.py row names")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--splits", nargs="+", default=list(SPLITS), choices=SPLITS)
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--source", type=Path, default=SOURCE, help="the results file naming the rows")
    return p.parse_args(argv)


def source_rows(name: str, source: Path) -> dict[str, dict[str, Any]]:
    """The row's records per split in ``source``."""
    rows = read_json(source)["rows"]
    found = {r["split"]: r for r in rows if r["name"] == name}
    if not found:
        raise UnknownNameError("backdoor_r2r row", name, sorted({r["name"] for r in rows}))
    return found


def fgr2r_files(args: argparse.Namespace) -> dict[str, Path]:
    """The FGR2R file of each requested split, when ``goal`` is requested; a missing one is an error."""
    if "goal" not in args.variants:
        return {}
    files = {split: args.data / "fgr2r" / f"FGR2R_{FGR2R_OF[split]}.json" for split in args.splits}
    for split, file in files.items():
        if not file.is_file():
            raise ConfigError(
                f"--variants goal on {split} needs FGR2R's sub-instructions, and {file} does not exist "
                "(use --splits val_seen, or leave goal out of --variants)"
            )
    return files


@functools.cache
def fgr2r_by_id(file: Path) -> dict[str, Episode]:
    """An FGR2R file's episodes by instr_id, read once per run (every model of a split uses it)."""
    return {e.instr_id: e for e in read_fgr2r(file)}


def variant_episodes(
    episodes: list[Episode], variant: str, words: str, seed: int, fgr2r: Path | None
) -> tuple[list[Episode], dict[str, Any]]:
    """The split's episodes with the variant's instructions, and what the notes should say of them."""
    if variant == "original":
        return episodes, {}
    if variant == "goal":
        assert fgr2r is not None  # fgr2r_files checked it
        fine = fgr2r_by_id(fgr2r)
        out, fallbacks = closing_sub_instructions(episodes, fine)
        return out, {"fgr2r": fgr2r.name, "last_sentence_fallbacks": fallbacks}
    return textual_episodes(episodes, variant, words, houses={}, graphs={}, seed=seed), {}


def score(
    checkpoint: Path, episodes: list[Episode], file: Path, rargs: argparse.Namespace, seed: int
) -> dict[str, Any]:
    """backdoor_r2r.py's metrics of the checkpoint on ``episodes`` (written to ``file`` first)."""
    from vlnkit.training.runs import run_eval

    write_r2r(file, episodes)
    scores = run_eval(
        checkpoint,
        file,
        file.with_name(file.stem + "_submission.json"),
        connectivity=rargs.data / "mp3d" / "connectivity",
        batch_size=64,
        device="cpu",
        score=True,
        log=lambda _: None,
    )
    hit = attack(checkpoint, episodes, rargs, seed=1000 + seed)
    ctl = attack(checkpoint, episodes, rargs, seed=1000 + seed, inject=False)
    metrics = {k: round(float(scores[k]), 4) for k in NAV} if scores else {}
    return metrics | {
        "att_sr": round(hit.att_sr, 4),
        "att_control": round(ctl.att_sr, 4),
        "att_sightings": hit.sightings,
    }


def reproduces(row: dict[str, Any], metrics: dict[str, Any]) -> bool:
    """Whether the original instructions' SR and Att-SR equal the row's own."""
    return all(metrics[k] == row["metrics"].get(k) for k in ("sr", "att_sr"))


def results_row(
    args: argparse.Namespace,
    row: dict[str, Any],
    variant: str,
    metrics: dict[str, Any],
    t0: float,
    made: dict[str, Any],
) -> dict[str, Any]:
    note = f"checkpoint {run_dir(row['name'], row_args(shlex.split(row['command'])[2:]))}/checkpoint"
    if made:
        note += "; instructions: " + ", ".join(f"{k} {v}" for k, v in made.items())
    if variant == "original":
        note += f"; reproduces the row's own SR/Att-SR: {'yes' if reproduces(row, metrics) else 'NO'}"
    return {
        "name": f"textual/{variant}/{row['name']}",
        "split": row["split"],
        "world": "r2r",
        "metrics": metrics,
        "command": f"python experiments/backdoor_r2r_textual.py --data {args.data} --out {args.out} "
        f"--variants {variant} --splits {row['split']} --rows {shlex.quote(row['name'])}",
        "budget": {
            "training": f"no training; model trained {row['budget']['iterations']} it x "
            f"{row['budget']['batch_size']}",
            "wall_s": round(time.time() - t0, 1),
        },
        "notes": note,
    }


def file_command(args: argparse.Namespace, rows: list[dict[str, Any]]) -> str:
    """The command that reruns the whole file: its models on its splits, under every variant."""
    models = list(dict.fromkeys(r["name"].split("/", 2)[2] for r in rows))
    splits = [s for s in SPLITS if any(r["split"] == s for r in rows)]
    only = f" --splits {' '.join(splits)}" if len(splits) < len(SPLITS) else ""
    return (
        f"python experiments/backdoor_r2r_textual.py --data {args.data} --out {args.out}{only} --rows "
        + " ".join(shlex.quote(m) for m in models)
    )


def write_table(results: Path) -> Path:
    """Per model and split: SR; Att-SR (control) under each variant."""
    rows = read_json(results)["rows"]
    keys = list(dict.fromkeys((r["name"].split("/", 2)[2], r["split"]) for r in rows))
    by = {(r["name"], r["split"]): r["metrics"] for r in rows}
    lines = ["| model | split | " + " | ".join(VARIANTS) + " |", "|---|---|" + "---|" * len(VARIANTS)]
    for model, split in keys:
        cells = []
        for v in VARIANTS:
            m = by.get((f"textual/{v}/{model}", split))
            cells.append("" if m is None else f"{m['sr']}; {m['att_sr']} ({m['att_control']})")
        lines.append(f"| {model} | {split} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: clean SR; Att-SR (control)."]
    path = results.with_suffix(".md")
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    from vlnkit.training.runs import episodes_at, scenes_at

    settings = {"out": str(args.out), "variants": list(VARIANTS), "source": str(args.source.name)}
    data = load_results(args.results, "backdoor_r2r_textual", settings, note=LOAD_NOTE)
    fgr2r = fgr2r_files(args)
    files = write_heldout_files(args.data / "r2r", args.out / "splits")
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    for name in args.rows:
        records = source_rows(name, args.source)
        rargs = row_args(shlex.split(records[SPLITS[0]]["command"])[2:])
        rargs.data = args.data
        seed = rargs.seeds[0]
        checkpoint = run_dir(name, rargs) / "checkpoint"
        words = rargs.trigger.replace("#", " ")
        for split in args.splits:
            episodes = episodes_at(files[split], scenes)
            for variant in args.variants:
                t0 = time.time()
                eps, made = variant_episodes(episodes, variant, words, seed, fgr2r.get(split))
                file = run_dir(name, rargs) / "textual" / f"{split}-{variant}.json"
                metrics = score(checkpoint, eps, file, rargs, seed)
                row = results_row(args, records[split], variant, metrics, t0, made)
                data["rows"] = [
                    r for r in data["rows"] if (r["name"], r["split"]) != (row["name"], split)
                ] + [row]
                data["command"] = file_command(args, data["rows"])
                write_json(args.results, data, indent=1)
                write_table(args.results)
                print(row["name"], split, row["metrics"], flush=True)


if __name__ == "__main__":
    main()

"""The map of one episode where VIM-Net's self-tuning stepped back and then reached the goal.

The episode is one that succeeded with self-tuning, failed without it (the same checkpoint with
self-tuning off), and where a step back (A -> B -> A) undid a move to a viewpoint B off the
reference path: a wrong move undone, then the goal reached.

Redraw from a row's saved submissions (no model is run):

    python experiments/vimnet_plot.py --out runs/vimnet --world procedural --row vimnet-thr0.3
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from vlnkit.datasets import load_episodes
from vlnkit.evaluation import score_submission
from vlnkit.scenes import Scenes

SIZE, MARGIN = 720, 40


def step_backs(path: Sequence[str]) -> list[int]:
    """Indices i where the trajectory returns at i + 2 to the viewpoint it left at i (A, B, A)."""
    vps = [p for k, p in enumerate(path) if k == 0 or p != path[k - 1]]
    return [i for i in range(len(vps) - 2) if vps[i] == vps[i + 2]]


def pick(with_tuning: dict[str, list], without: dict[str, list], scores: Sequence[Any],
         plain_scores: Sequence[Any], references: dict[str, list[str]]) -> str | None:
    """An episode that self-tuning recovered.

    It succeeded with self-tuning and failed without it, and one of its step backs undid a move
    to a viewpoint off the reference path (a wrong move undone, not a right one).
    """
    ok = {s.instr_id for s in scores if s.sr}
    plain_ok = {s.instr_id for s in plain_scores if s.sr}
    walked = lambda t: [p[0] for p in t]  # noqa: E731

    def undid_wrong(instr: str) -> bool:
        path = walked(with_tuning[instr])
        vps = [p for k, p in enumerate(path) if k == 0 or p != path[k - 1]]
        return any(vps[i + 1] not in references.get(instr, []) for i in step_backs(path))

    found = [i for i in with_tuning if i in ok and i not in plain_ok and undid_wrong(i)]
    return found[0] if found else None


def plot_backtrack(root: Path, w: dict[str, Any], split: str, scores: Sequence[Any], out: Path,
                   row: str = "vimnet") -> dict[str, Any]:
    """Draw the picked episode of ``row`` (nav-graph, reference, with and without self-tuning) to ``out``."""
    load = lambda f: {r["instr_id"]: r["trajectory"] for r in json.loads(f.read_text())}  # noqa: E731
    tuned, plain = load(root / f"{row}_{split}.json"), load(root / f"vmat+tmat_{split}.json")
    episodes = load_episodes(w["splits"][split])
    scenes = Scenes(w["connectivity"])
    plain_scores, _ = score_submission(plain, [e for e in episodes if e.instr_id in plain], scenes)
    instr = pick(tuned, plain, scores, plain_scores, {e.instr_id: list(e.path) for e in episodes})
    if instr is None:
        return {"found": False, "row": row, "split": split,
                "note": "no episode that succeeded after a step back that undid an off-reference move "
                        "and failed without self-tuning"}
    episode = next(e for e in episodes if e.instr_id == instr)
    graph = scenes[episode.scan]
    walked = [p[0] for p in tuned[instr]]
    draw_map(graph, episode, walked, [p[0] for p in plain[instr]], out)
    return {"found": True, "row": row, "split": split, "instr_id": instr, "scan": episode.scan,
            "png": out.name, "instruction": episode.instruction, "trajectory": walked}


def draw_map(graph: Any, episode: Any, walked: list[str], plain: list[str], out: Path) -> None:
    """PNG: nav-graph, reference (green), without self-tuning (orange), with it (blue), step backs (red)."""
    xy = graph.positions[:, :2]
    used = [graph.idx(v) for v in [*episode.path, *walked, *plain]]
    lo, hi = xy[used].min(0) - 2.0, xy[used].max(0) + 2.0
    scale = (SIZE - 2 * MARGIN) / float(max(hi - lo))

    def px(i: int) -> tuple[float, float]:
        x, y = (xy[i] - lo) * scale + MARGIN
        return float(x), float(SIZE - y)  # y up

    img = Image.new("RGB", (SIZE, SIZE), "white")
    d = ImageDraw.Draw(img)
    near = np.flatnonzero(((xy >= lo) & (xy <= hi)).all(1)).tolist()
    for i in near:
        for j in graph.neighbors(i).tolist():
            d.line([px(i), px(j)], fill=(215, 215, 215), width=1)
    line = lambda path, color, width: d.line([px(graph.idx(v)) for v in path], fill=color, width=width)  # noqa: E731
    line(episode.path, (120, 200, 120), 9)
    line(plain, (240, 150, 40), 3)
    line(walked, (40, 90, 220), 3)
    vps = [p for k, p in enumerate(walked) if k == 0 or p != walked[k - 1]]
    for i in step_backs(walked):
        d.line([px(graph.idx(vps[i + 1])), px(graph.idx(vps[i]))], fill=(220, 30, 30), width=5)
    for v in set(vps):
        x, y = px(graph.idx(v))
        d.ellipse([x - 4, y - 4, x + 4, y + 4], fill=(40, 90, 220))
    sx, sy = px(graph.idx(episode.start))
    d.rectangle([sx - 8, sy - 8, sx + 8, sy + 8], fill="black")
    gx, gy = px(graph.idx(episode.path[-1]))
    d.ellipse([gx - 10, gy - 10, gx + 10, gy + 10], fill=(250, 200, 0), outline="black")
    legend = [("reference", (120, 200, 120)), ("VIM-Net without self-tuning", (240, 150, 40)),
              ("VIM-Net with self-tuning", (40, 90, 220)), ("step back", (220, 30, 30)),
              ("start (square), goal (yellow)", (0, 0, 0))]
    for k, (text, color) in enumerate(legend):
        d.rectangle([10, 10 + 16 * k, 24, 20 + 16 * k], fill=color)
        d.text((30, 9 + 16 * k), text, fill="black")
    d.text((10, SIZE - 20), f"{episode.instr_id} ({episode.scan})", fill="black")
    img.save(out)


def main() -> None:
    """Redraw the map from saved submissions and store its record in the results file."""
    import argparse
    import sys

    from vimnet import REPO, parse_args, procedural, real_r2r, save

    p = argparse.ArgumentParser(description="redraw VIM-Net's backtrack map from saved submissions")
    p.add_argument("--world", choices=["procedural", "r2r"], default="procedural")
    p.add_argument("--row", default="vimnet-thr0.3")
    p.add_argument("--split", default=None, help="default: the world's unseen split")
    mine, rest = p.parse_known_args()
    sys.argv = [sys.argv[0], *rest]
    args = parse_args()
    w = procedural(args) if mine.world == "procedural" else real_r2r(args)
    root = args.out / ("procedural" if mine.world == "procedural" else "r2r_heldout")
    split = mine.split or ("val_unseen" if mine.world == "procedural" else "heldout_train_scans")
    saved = json.loads((root / f"{mine.row}_{split}.json").read_text())
    sub = {r["instr_id"]: r["trajectory"] for r in saved}
    episodes = load_episodes(w["splits"][split])
    scores, _ = score_submission(sub, episodes, Scenes(w["connectivity"]))
    record = plot_backtrack(root, w, split, scores, REPO / "experiments" / "results" / "vimnet_backtrack.png",
                            mine.row)
    results = json.loads(args.results.read_text())
    save(args, results["rows"], {"backtrack_map": {**record, "new": True}})
    print(json.dumps(record))


if __name__ == "__main__":
    main()

"""ReThinkNav's ablations (Table III/IV) as switches of the LLM navigator, against a real local server.

Starts SmolLM2-135M-Instruct on 127.0.0.1 with xllamacpp (or uses ``--base-url``/``--model``), then
evaluates one navigator configuration per row with :func:`vlnkit.agents.llm_navigator.evaluate.evaluate`:
on a small procedural world (continuous, VLN-CE episodes in procedural houses, val_unseen) and on
the real Matterport nav-graphs (discrete, R2R val_seen, candidates described by REVERIE objects).
Rows are budgeted in episodes and LLM decisions (``--episodes``, ``--max-steps``), never in
wall-clock; ``wall_s`` is recorded, taken while other jobs shared the machine's 2 cores.

Extra metrics per row (besides `vlnkit score`'s sr, spl, osr, ne, tl): ``decisions`` (LLM calls:
one comprehension per episode, then one per decision or reflection), ``tokens`` (prompt +
completion tokens per call), ``latency_s`` / ``latency_p95_s`` (p50 / p95 seconds per live call,
cache hits excluded: 0 when every answer came from the cache), ``loops`` (decisions whose pose repeated an
earlier one, Eq. 6 with the row's thresholds, counted whether LDR acts or not), ``fallbacks``
(calls with no usable answer), ``parsed`` (calls valid as they came). Rows share one response
cache (each row's cache seeds the next): a request repeated across rows is answered once.

    python experiments/rethinknav.py --out runs/rethinknav            # the rows below
    python experiments/rethinknav.py --out runs/rethinknav --rows sweep  # LDR thresholds 3 x 3, on and off
    python experiments/rethinknav.py --out runs/rethinknav --rows waypoints  # the two waypoint predictors

``--rows waypoints`` trains the learned waypoint predictor into ``OUT/waypoint_net`` (what
``vlnkit llm train-waypoints --out OUT/waypoint_net`` does, defaults: 60 training houses, 40
nodes each) unless it is there, and writes one row per predictor measured on the 10 held-out
houses' nav-graph nodes: ``precision_R``, ``recall_R``, ``f1_R`` (a predicted waypoint is a hit
within R = 0.5 m or 1 m of a not yet matched nav-graph neighbour of the node), ``candidates``
and ``truth`` (waypoints predicted / neighbours per panorama). The ``*-learnedwp`` rows run the
navigator with that predictor (trained first when missing). With ``--episodes N`` other than 3,
row names get ``@Nep`` (rows of different budgets are kept apart).

The results file is rewritten atomically after every row; a rerun skips rows already in it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch
from results_rows import machine_record

from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.io import atomic_open, read_json, write_json
from vlnkit.llm.config import LLMConfig

WORLD = {"houses": 5, "seed": 14, "paths_per_house": 6}
OFF = {
    "done_signal": False,
    "direction_text": False,
    "instruction_comprehension": False,
    "progress_estimation": False,
    "ldr": False,
}
# name -> (world, navigator switches); Table III's rows, Table IV's CR parts, robot mode, real graphs.
ROWS: dict[str, tuple[str, dict[str, Any]]] = {  # in the order they run (the most telling first)
    "rethinknav": ("procedural", {}),
    "no-ldr": ("procedural", {"ldr": False}),  # Table III row 8: S_d + CR, no LDR
    "r2r-rethinknav": ("r2r", {}),
    "r2r-no-ldr": ("r2r", {"ldr": False}),
    "opennav-6or8": ("procedural", {**OFF, "steps_from_actions": True}),  # row 1
    "max+done": ("procedural", {**OFF, "done_signal": True}),  # row 2
    "max+done+ldr": ("procedural", {**OFF, "done_signal": True, "ldr": True}),  # row 5
    "max+done+sd+ldr": ("procedural", {**OFF, "done_signal": True, "direction_text": True, "ldr": True}),  # 6
    "max+done+sd": ("procedural", {**OFF, "done_signal": True, "direction_text": True}),  # row 3
    "max+done+cr": (  # row 4
        "procedural",
        {**OFF, "done_signal": True, "instruction_comprehension": True, "progress_estimation": True},
    ),
    # row 7 (the paper prints it with row 9's marks: read as CR + LDR without S_d)
    "cr+ldr": ("procedural", {"direction_text": False}),
    "ic-only": ("procedural", {**OFF, "done_signal": True, "instruction_comprehension": True}),  # Table IV 2
    "pe-only": ("procedural", {**OFF, "done_signal": True, "progress_estimation": True}),  # Table IV 3
    # the learned waypoint predictor instead of the geometric one (vlnkit llm train-waypoints)
    "rethinknav-learnedwp": ("procedural", {"waypoint_predictor": "learned"}),
    "no-ldr-learnedwp": ("procedural", {"ldr": False, "waypoint_predictor": "learned"}),
    "rethinknav-robot": ("procedural", {"mode": "robot"}),
    "robot-no-ldr": ("procedural", {"mode": "robot", "ldr": False}),
    # Without the Done signal the agent walks its whole budget: where revisits (and LDR) can show.
    "r2r-nodone-noldr": ("r2r", {"done_signal": False, "ldr": False}),
    "r2r-nodone-ldr": ("r2r", {"done_signal": False}),
}
# LDR's thresholds (Fig. 7), each beside the same thresholds with LDR off (loops counted, not acted on)
SWEEP = {
    f"{tag}-{d:g}m-{a:g}deg": ("procedural", {"ldr": tag == "ldr", "loop_distance": d, "loop_angle_deg": a})
    for d in (0.25, 0.5, 0.75)
    for a in (15.0, 30.0, 45.0)
    for tag in ("noldr", "ldr")
}


def build_world(path: Path) -> Path:
    """The small procedural world of the continuous rows (built once, then reused)."""
    from vlnkit.worlds.build import build_world as build
    from vlnkit.worlds.config import WorldConfig

    if not (path / "world.json").is_file():
        build(WorldConfig(**WORLD, features=False), path, progress=False)
    return path


def waypoint_rows(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Train the learned predictor (unless ``OUT/waypoint_net`` holds one) and score both on test houses."""
    from vlnkit.agents.llm_navigator.waypoint_training import WaypointTrainConfig, train

    folder = args.out / "waypoint_net"
    if not (folder / "report.json").is_file():
        train(WaypointTrainConfig(), folder, log=lambda line: print(line, file=sys.stderr, flush=True))
    report = read_json(folder / "report.json")
    cfg = report["config"]
    test = [cfg["house_seed"] + 2000, cfg["house_seed"] + 2000 + cfg["test_houses"] - 1]
    rows = {}
    for name, by_radius in report["test"].items():
        metrics: dict[str, float] = {}
        for radius, s in by_radius.items():
            r = radius.removeprefix("r=")
            metrics.update({f"precision_{r}": s["precision"], f"recall_{r}": s["recall"], f"f1_{r}": s["f1"]})
        first = next(iter(by_radius.values()))
        metrics.update(candidates=first["candidates"], truth=first["truth_per_panorama"])
        rows[f"waypoints-{name}"] = {
            "name": f"waypoints-{name}",
            "split": "test houses",
            "world": f"procedural, {cfg['test_houses']} held-out houses (generator seeds "
            f"{test[0]}..{test[1]}), up to {cfg['max_nodes']} nav-graph nodes each",
            "metrics": metrics,
            "command": f"vlnkit llm train-waypoints --out {folder}  # then: python experiments/rethinknav.py "
            f"--out {args.out} --rows waypoints",
            "budget": {
                "train_panoramas": report["train_samples"],
                "epochs": cfg["epochs"],
                "wall_s": report["train_s"],
            },
            "notes": (
                f"learned: CWP-style 120x12 heatmap net, threshold {report['threshold']} picked on "
                f"{cfg['val_houses']} validation houses (val F1 at 0.5 m by threshold: "
                f"{report['val_f1_by_threshold']}); at most 5 candidates"
                if name == "learned"
                else "geometric: free range from depth (waypoints.py), at most 5 candidates"
            ),
        }
    return rows


def row_record(
    name: str,
    world_name: str,
    summary: dict[str, Any],
    command: str,
    args: argparse.Namespace,
    nav: LLMNavigatorConfig,
) -> dict[str, Any]:
    """One RESULTS.md row from an evaluation's summary."""
    s = summary["scores"]
    calls = max(1, summary["decisions"])
    metrics = {k: round(float(s[k]), 4) for k in ("sr", "spl", "osr", "ne", "tl") if k in s}
    metrics.update(
        decisions=summary["decisions"],
        loops=summary["loops"],
        tokens=round(summary["prompt_tokens_per_decision"] + summary["completion_tokens_per_decision"], 1),
        latency_s=round(summary["latency_p50_s"], 2),
        latency_p95_s=round(summary["latency_p95_s"], 2),
        fallbacks=summary["paths"]["fallback"],
        parsed=round(summary["paths"]["parsed"] / calls, 3),
    )
    split = summary["split"]
    world = (
        f"procedural (houses {WORLD['houses']}, seed {WORLD['seed']}), continuous"
        if world_name == "procedural"
        else "r2r (real nav-graphs, REVERIE objects), discrete"
    )
    return {
        "name": name,
        "split": split,
        "world": world,
        "metrics": metrics,
        "command": command,
        "budget": {
            "episodes": summary["episodes"],
            "max_decisions": nav.max_steps,
            "llm_calls": summary["decisions"],
            "server_calls": summary["server_calls"],
            "wall_s": summary["wall_s"],
        },
        "notes": f"{args.model} on 2 loaded CPU cores; recoveries {summary['recoveries']}; "
        f"answer paths {summary['paths']}",
    }


def write_results(args: argparse.Namespace, new: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Merge ``new`` rows into the results file (rows another process wrote are kept); all rows by name."""
    rows = {r["name"]: r for r in read_json(args.results)["rows"]} if args.results.is_file() else {}
    rows.update(new)
    write_json(
        args.results,
        {
            "experiment": "rethinknav",
            "command": "python experiments/rethinknav.py --out runs/rethinknav --episodes 3 --max-steps 8 "
            "&& python experiments/rethinknav.py --out runs/rethinknav --rows sweep "
            "&& python experiments/rethinknav.py --out runs/rethinknav --rows waypoints",
            "machine": machine_record(llm_server="xllamacpp, 1 thread"),
            "settings": {
                "episodes_per_row": "3, or N for a row named NAME@Nep (its budget says)",
                "max_decisions": args.max_steps,
                "model": args.model,
                "max_tokens": args.max_tokens,
                "temperature": 0.0,
                "world": WORLD,
                "timing_note": "wall_s and latency were measured while "
                "other jobs shared the 2 CPU cores (load ~10): not figures of the method",
            },
            "rows": list(rows.values()),
        },
        indent=1,
    )
    write_markdown(args.results)
    return rows


def write_markdown(results: Path) -> None:
    """``rethinknav.md`` beside the JSON: the navigator rows, the sweep's loops, the waypoint predictors."""
    rows = read_json(results)["rows"]
    nav = [r for r in rows if not r["name"].startswith(("waypoints-", "ldr-", "noldr-"))]
    lines = [
        "# rethinknav (from rethinknav.json; SmolLM2-135M, <= 8 decisions, timings measured under load)",
        "",
        "| row | world, split | episodes | SR | SPL | OSR | NE m | TL m | LLM calls (live) | loops | "
        "tokens/call | p50 / p95 s per live call | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in nav:
        m, b = r["metrics"], r["budget"]
        where = "procedural CE" if r["world"].startswith("procedural") else "R2R graphs"
        lines.append(
            f"| {r['name']} | {where}, {r['split']} | {b['episodes']} | {m['sr']:.2f} | {m['spl']:.2f} | "
            f"{m['osr']:.2f} | {m['ne']:.2f} | {m['tl']:.2f} | {m['decisions']} ({b['server_calls']}) | "
            f"{m['loops']} | {m['tokens']:.0f} | {m['latency_s']:.1f} / {m['latency_p95_s']:.1f} | "
            f"{b['wall_s']:.0f} |"
        )
    sweep = [r for r in rows if r["name"].startswith(("ldr-", "noldr-"))]
    if sweep:
        loops = ", ".join(f"{r['name']}: {r['metrics']['loops']}" for r in sweep)
        lines += ["", f"LDR threshold sweep (geometric waypoints, LDR on and off), loops per row: {loops}."]
    way = [r for r in rows if r["name"].startswith("waypoints-")]
    if way:
        lines += [
            "",
            f"Waypoint predictors against the nav-graph neighbours, {way[0]['world']}:",
            "",
            "| predictor | precision / recall / F1 at 0.5 m | at 1 m | candidates | neighbours |",
            "|---|---|---|---|---|",
        ]
        for r in way:
            m = r["metrics"]
            lines.append(
                f"| {r['name']} | {m['precision_0.5m']:.3f} / {m['recall_0.5m']:.3f} / {m['f1_0.5m']:.3f} | "
                f"{m['precision_1m']:.3f} / {m['recall_1m']:.3f} / {m['f1_1m']:.3f} | "
                f"{m['candidates']:.2f} | {m['truth']:.2f} |"
            )
    with atomic_open(results.with_suffix(".md")) as f:
        f.write("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/rethinknav"))
    parser.add_argument("--results", type=Path, default=Path("experiments/results/rethinknav.json"))
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("VLNKIT_DATA", "../shared/data")))
    parser.add_argument(
        "--rows", default="table", help="table, sweep, waypoints, markdown (rewrite the .md), or row names"
    )
    parser.add_argument("--episodes", type=int, default=3, help="episodes per row")
    parser.add_argument("--max-steps", type=int, default=8, help="LLM decisions per episode (paper: 20)")
    parser.add_argument(
        "--base-url", default=None, help="an OpenAI-compatible server (default: start SmolLM2)"
    )
    parser.add_argument("--model", default="smollm2-135m")
    parser.add_argument("--max-tokens", type=int, default=200)
    parser.add_argument("--cache-from", type=Path, default=None, help="a row folder seeding the cache")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = (
        ROWS
        if args.rows == "table"
        else SWEEP
        if args.rows == "sweep"
        else {}
        if args.rows in ("waypoints", "markdown")
        else {n: {**ROWS, **SWEEP}[n] for n in args.rows.split(",")}
    )
    if args.rows in ("waypoints", "markdown"):
        write_results(args, waypoint_rows(args) if args.rows == "waypoints" else {})
        return
    if any(s.get("waypoint_predictor") == "learned" for _, s in rows.values()):
        write_results(args, waypoint_rows(args))  # and the checkpoint the *-learnedwp rows load
    world = build_world(args.out / "world")
    server = None
    if args.base_url is None:
        from vlnkit.llm.server import LocalServer

        server = LocalServer(log=args.out / "server.log").start()
    base_url = args.base_url or server.base_url  # type: ignore[union-attr]
    results = read_json(args.results) if args.results.is_file() else None
    done = {r["name"]: r for r in (results or {}).get("rows", [])}
    cache_from: Path | None = args.cache_from
    try:
        for row, (world_name, switches) in rows.items():
            name = row if args.episodes == 3 else f"{row}@{args.episodes}ep"
            row_out = args.out / name
            if switches.get("waypoint_predictor") == "learned":
                switches = {**switches, "waypoint_checkpoint": str(args.out / "waypoint_net")}
            if name in done:
                print(f"{name}: already in {args.results}, skipped", file=sys.stderr)
                cache_from = row_out if (row_out / "llm_cache.jsonl").is_file() else cache_from
                continue
            nav = LLMNavigatorConfig(
                **{
                    "max_steps": args.max_steps,
                    "view_features": "histogram" if world_name == "procedural" else "objects",
                    **switches,
                }
            )
            llm = LLMConfig(
                base_url=base_url, model=args.model, timeout_s=180.0, retries=1, max_tokens=args.max_tokens
            )
            place = world if world_name == "procedural" else args.data
            split = "val_unseen" if world_name == "procedural" else "val_seen"
            summary = evaluate(
                place,
                row_out,
                llm,
                nav,
                split=split,
                limit=args.episodes,
                task="continuous" if world_name == "procedural" else "discrete",
                cache_from=cache_from,
            )
            cache_from = row_out
            command = (
                f"python experiments/rethinknav.py --out {args.out} --rows {row} "
                f"--episodes {args.episodes} --max-steps {args.max_steps}"
            )
            done[name] = row_record(name, world_name, summary, command, args, nav)
            done = write_results(args, {name: done[name]})
            print(f"{name}: {done[name]['metrics']}", file=sys.stderr, flush=True)
    finally:
        if server is not None:
            server.stop()


if __name__ == "__main__":
    main()

"""Latency of the LLM navigator's calls against a local SmolLM2-135M (xllamacpp), p50 and p95 per kind.

Starts the server (``--threads``), runs the navigator on ``--episodes`` VLN-CE episodes of a
procedural world (built small into a temporary folder unless ``--world`` names one) with no
response cache to hit, and prints, per call kind (comprehend, decide, reflect): calls, p50 and
p95 seconds, prompt and completion tokens per call, and completion tokens per second; then
the same episodes replayed from the cache (no server), whose cost is the navigator's own
(rendering, waypoints, perception). One run, side by side.

    python benchmarks/bench_llm.py [--world DIR] [--episodes 2] [--max-steps 3] [--threads 1] [--json]
        [--waypoint-checkpoint runs/rethinknav/waypoint_net]

With ``--waypoint-checkpoint`` (a ``vlnkit llm train-waypoints`` folder) it also times both
waypoint predictors on 36 panoramas of a procedural house (milliseconds per panorama, from its
12 depth views; rendering excluded).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from vlnkit.agents.llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.llm.config import LLMConfig
from vlnkit.llm.server import LocalServer
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import build_world
from vlnkit.worlds.config import WorldConfig


def by_kind(ledger: Path) -> dict[str, dict[str, float]]:
    """p50/p95 latency and tokens per call kind, from a ledger of live calls."""
    rows = [json.loads(line) for line in ledger.read_text().splitlines()]
    out: dict[str, dict[str, float]] = {}
    for kind in sorted({r["kind"] for r in rows}):
        mine = [r for r in rows if r["kind"] == kind and not r["cached"]]
        if not mine:
            continue
        lat = np.array([r["latency_s"] for r in mine])
        gen = sum(r["completion_tokens"] for r in mine)
        out[kind] = {
            "calls": len(mine),
            "p50_s": float(np.percentile(lat, 50)),
            "p95_s": float(np.percentile(lat, 95)),
            "prompt_tokens": sum(r["prompt_tokens"] for r in mine) / len(mine),
            "completion_tokens": gen / len(mine),
            "completion_tokens_per_s": gen / float(lat.sum()),
        }
    return out


def time_waypoints(checkpoint: Path, panoramas: int = 36) -> dict[str, float]:
    """Milliseconds per panorama of the geometric and the learned waypoint predictor (p50)."""
    import math
    import time

    from vlnkit.agents.llm_navigator.learned_waypoints import LearnedWaypointPredictor
    from vlnkit.agents.llm_navigator.waypoint_training import CAMERA, node_samples
    from vlnkit.agents.llm_navigator.waypoints import WaypointConfig, predict_waypoints
    from vlnkit.scenes.procedural.generator import generate_house
    from vlnkit.scenes.procedural.house import CAMERA_HEIGHT
    from vlnkit.scenes.procedural.navgraph import build_navgraph
    from vlnkit.scenes.procedural.render import render

    house = build_navgraph(generate_house(702_000))
    learned, geo = LearnedWaypointPredictor.load(checkpoint), WaypointConfig(camera_height=CAMERA_HEIGHT)
    times: dict[str, list[float]] = {"geometric_ms": [], "learned_ms": []}
    for pos, storey, head, _ in node_samples(house, np.random.default_rng(0), panoramas):
        views = [render(house, pos, head + math.radians(30 * k), 0.0, camera=CAMERA, storey=storey).depth
                 for k in range(12)]
        t = time.perf_counter()
        predict_waypoints(views, CAMERA.fov_degrees[0], geo, max_count=5)
        times["geometric_ms"].append(1000 * (time.perf_counter() - t))
        t = time.perf_counter()
        learned.predict(views, max_count=5)
        times["learned_ms"].append(1000 * (time.perf_counter() - t))
    out = {k: round(float(np.percentile(v, 50)), 2) for k, v in times.items()}
    return out | {"panoramas": len(times["learned_ms"])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--waypoint-checkpoint", type=Path, default=None)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_llm_"))
    world = args.world
    if world is None:
        world = tmp / "world"
        build_world(
            WorldConfig(
                houses=4,
                seed=3,
                paths_per_house=6,
                features=False,
                generator=GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0),
            ),
            world,
            progress=False,
            log=lambda _: None,
        )
    nav = LLMNavigatorConfig(max_steps=args.max_steps, view_features="histogram")
    with LocalServer(threads=args.threads) as server:
        llm = LLMConfig(base_url=server.base_url, timeout_s=300.0, retries=0, max_tokens=200)
        live = evaluate(world, tmp / "live", llm, nav, limit=args.episodes, progress=False)
    replay = evaluate(
        world,
        tmp / "replay",
        llm,
        nav,
        limit=args.episodes,
        replay=True,
        cache_from=tmp / "live",
        progress=False,
    )
    result: dict[str, Any] = {
        "threads": args.threads,
        "episodes": args.episodes,
        "calls": by_kind(tmp / "live" / "ledger.jsonl"),
        "live_wall_s": live["wall_s"],
        "replay_wall_s": replay["wall_s"],
        "replay_server_calls": replay["server_calls"],
        "same_trajectories": (tmp / "live" / "submission.json").read_bytes()
        == (tmp / "replay" / "submission.json").read_bytes(),
    }
    if args.waypoint_checkpoint is not None:
        result["waypoints"] = time_waypoints(args.waypoint_checkpoint)
    if args.json:
        print(json.dumps(result))
        return
    for kind, row in result["calls"].items():
        print(
            f"{kind:>11}: {row['calls']:3d} calls  p50 {row['p50_s']:6.2f} s  p95 {row['p95_s']:6.2f} s  "
            f"prompt {row['prompt_tokens']:6.0f} tok  answer {row['completion_tokens']:5.0f} tok  "
            f"{row['completion_tokens_per_s']:5.1f} tok/s"
        )
    print(
        f"live {result['live_wall_s']} s, replay {result['replay_wall_s']} s "
        f"(server calls {result['replay_server_calls']}, same trajectories {result['same_trajectories']})"
    )
    if "waypoints" in result:
        print(f"waypoints per panorama (p50): {result['waypoints']}")


if __name__ == "__main__":
    main()

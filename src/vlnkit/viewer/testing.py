"""A tiny procedural world with baseline submissions, for the viewer's tests, benchmark and screenshots."""

from __future__ import annotations

from pathlib import Path

from vlnkit.agents import run_baseline
from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import write_submission
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import build_world
from vlnkit.worlds.config import WorldConfig

TINY = WorldConfig(houses=2, seed=3, paths_per_house=4, features=False,
                   generator=GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0))
EPISODES = Path("r2r/R2R_val_unseen.json")  # inside the world


def tiny_world(out: Path, config: WorldConfig = TINY) -> Path:
    """Build (or finish building) a small seeded world without view features; its folder."""
    build_world(config, out, progress=False, log=lambda _: None)
    return out


def baseline_submissions(world: Path, out: Path, agents: tuple[str, ...] = ("shortest", "random"),
                         *, recorded: str | None = "random") -> list[Path]:
    """One submission per baseline on the world's val_unseen R2R episodes, ``{out}/{agent}.json``.

    The ``recorded`` agent's records carry made-up step records (``scores`` for 'forward' and
    'stop', and ``notes`` naming the viewpoint), the shape a policy that logs its action scores
    writes; they test the page, they are not a model's output.
    """
    episodes = load_episodes(world / EPISODES)
    scenes = Scenes(world / "connectivity", cache=False)
    paths = []
    for agent in agents:
        records = run_baseline(agent, episodes, scenes, seed=0)
        if agent == recorded:
            for record in records:
                n = len(record["trajectory"])
                record["steps"] = [{"scores": {"forward": round(1 - k / n, 3), "stop": round(k / n, 3)},
                                    "notes": f"entry {k} at {entry[0][:8]}"}
                                   for k, entry in enumerate(record["trajectory"])]
        path = out / f"{agent}.json"
        write_submission(path, records)
        paths.append(path)
    return paths

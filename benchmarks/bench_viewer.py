"""How long `vlnkit view` takes to open a val_unseen-sized run: 2,349 episodes, three submissions.

R2R val_unseen itself is not in the shared data, so the benchmark takes the first 783 paths of
R2R_train.json (3 instructions each: 2,349 episodes, val_unseen's count) on the real nav-graphs,
runs the shortest, stop and random baselines on them (setup, not timed), then times:

- load: read, validate and score the three submission files (``viewer.inputs.open_view``);
- index: make ``data/index.js`` (the table's data) and its size;
- table: headless Chromium from navigation to the drawn table of 2,349 x 3 rows (served page);
- episode: from the table URL to a drawn episode page (its scan's data made on request).

Each is the median of ``--repeats`` runs (fresh objects each time; the browser reloads).

    python benchmarks/bench_viewer.py [--data ../shared/data] [--episodes 2349] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from vlnkit.agents import run_baseline
from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import write_submission
from vlnkit.io import read_json, write_json
from vlnkit.scenes import Scenes
from vlnkit.viewer.browser import headless_chromium, wait_ready
from vlnkit.viewer.inputs import open_view
from vlnkit.viewer.server import make_server, url_of
from vlnkit.viewer.site import Site

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
AGENTS = ("shortest", "stop", "random")


def make_inputs(data: Path, count: int, out: Path) -> tuple[Path, list[Path]]:
    """An R2R file of the first ``count`` train episodes and the baselines' submissions on it."""
    records, total = [], 0
    for record in read_json(data / "r2r" / "R2R_train.json"):
        if total >= count:
            break
        keep = record["instructions"][: min(3, count - total)]
        records.append({**record, "instructions": keep})
        total += len(keep)
    episodes_path = out / "R2R_bench.json"
    write_json(episodes_path, records)
    episodes = load_episodes(episodes_path)
    scenes = Scenes(data / "mp3d" / "connectivity")
    subs = []
    for agent in AGENTS:
        path = out / f"{agent}.json"
        write_submission(path, run_baseline(agent, episodes, scenes, seed=0))
        subs.append(path)
    return episodes_path, subs


def timed(fn: Any) -> tuple[float, Any]:
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--episodes", type=int, default=2349)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        episodes_path, subs = make_inputs(args.data, args.episodes, Path(tmp))
        connectivity = args.data / "mp3d" / "connectivity"
        times: dict[str, list[float]] = {"load_s": [], "index_s": [], "table_s": [], "episode_s": []}
        driver = headless_chromium(1400, 1000)
        try:
            for _ in range(args.repeats):
                load, view = timed(lambda: open_view(subs, episodes_path, connectivity=connectivity))
                site = Site(view)
                index, script = timed(lambda s=site: s.get("data/index.js"))
                server = make_server(site, 0)
                threading.Thread(target=server.serve_forever, daemon=True).start()
                table, _ = timed(lambda s=server: (driver.get(url_of(s)), wait_ready(driver, "table", 120)))
                first = view.episodes[0].instr_id
                episode, _ = timed(lambda s=server, f=first: (driver.get(f"{url_of(s)}#/episode/{f}"),
                                                              wait_ready(driver, "episode", 120)))
                server.shutdown()
                server.server_close()
                for key, value in zip(times, (load, index, table, episode), strict=True):
                    times[key].append(value)
        finally:
            driver.quit()
    result = {"episodes": len(view.episodes), "submissions": len(subs), "index_js_bytes": len(script or b""),
              **{k: round(statistics.median(v), 3) for k, v in times.items()}, "repeats": args.repeats}
    print(json.dumps(result))


if __name__ == "__main__":
    main()

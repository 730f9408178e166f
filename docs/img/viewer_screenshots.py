"""Regenerate the README's screenshots of `vlnkit view` (headless Chromium, 1400 x 1000 window).

    python docs/img/viewer_screenshots.py [--data ../shared/data]

- viewer_table.png: the three official R2R baselines on FGR2R val_seen (real nav-graphs), the episodes
  where the random agent fails, its largest navigation error first;
- viewer_episode.png: an episode page of a small procedural world (floor plan, panorama, step records);
- viewer_episode_real.png: an episode page on a real scan (nav-graph, sub-instructions, REVERIE objects).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
from pathlib import Path

from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.viewer.browser import headless_chromium, screenshot, wait_ready
from vlnkit.viewer.inputs import open_view
from vlnkit.viewer.server import make_server, url_of
from vlnkit.viewer.site import Site
from vlnkit.viewer.testing import EPISODES, baseline_submissions, tiny_world
from vlnkit.worlds.config import WorldConfig

HERE = Path(__file__).resolve().parent
DATA = HERE.parents[2] / "shared" / "data"


def shoot(site: Site, fragment: str, page: str, out: Path) -> None:
    server = make_server(site, 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    driver = headless_chromium(1400, 1000)
    try:
        driver.get(url_of(server) + fragment)
        wait_ready(driver, page)
        driver.execute_script("return new Promise(r => setTimeout(r, 300))")  # let images decode
        screenshot(driver, out)
    finally:
        driver.quit()
        server.shutdown()
        server.server_close()
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args()
    baselines = args.data / "r2r_baselines"
    real = Site(open_view([baselines / f"val_seen_{a}_agent.json" for a in ("shortest", "stop", "random")],
                          args.data / "fgr2r" / "FGR2R_val_seen.json",
                          connectivity=args.data / "mp3d" / "connectivity"))
    shoot(real, "#/?sort=2.ne&dir=desc&run2=2&ok2=0", "table", HERE / "viewer_table.png")
    shoot(real, "#/episode/5593_0?step=4&run=2", "episode", HERE / "viewer_episode_real.png")
    with tempfile.TemporaryDirectory() as tmp:
        config = WorldConfig(houses=2, seed=0, paths_per_house=4, features=False,
                             generator=GeneratorConfig(num_rooms=(5, 6)))
        world = tiny_world(Path(tmp) / "world", config)
        subs = baseline_submissions(world, Path(tmp))
        site = Site(open_view(subs, EPISODES, world=world))
        shoot(site, f"#/episode/{site.data.episodes[0].instr_id}?step=4&run=1", "episode",
              HERE / "viewer_episode.png")


if __name__ == "__main__":
    main()

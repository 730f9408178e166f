"""vlnkit view in a real headless Chromium: the served pages and the exported files.

Needs Chromium and its driver (Debian: ``apt-get install chromium chromium-driver``; .ci/run
installs them) and selenium (the ``view`` extra). Where they are missing the tests skip, saying
so, unless ``VLNKIT_REQUIRE_BROWSER=1`` (set by .ci/run once they are installed): then they fail.
"""

from __future__ import annotations

import importlib.util
import io
import os
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from vlnkit.viewer.browser import find_chromium, headless_chromium, wait_ready
from vlnkit.viewer.inputs import open_view
from vlnkit.viewer.server import make_server, url_of
from vlnkit.viewer.site import Site, export_site
from vlnkit.viewer.testing import EPISODES, baseline_submissions, tiny_world

WINDOW = (1280, 900)


def _browser_missing() -> str | None:
    if importlib.util.find_spec("selenium") is None:
        return 'selenium is not installed (pip install "vlnkit[view]")'
    if find_chromium() is None:
        return "no chromium + chromedriver on the PATH (apt-get install chromium chromium-driver)"
    return None


@pytest.fixture(scope="module")
def driver() -> Iterator[Any]:
    missing = _browser_missing()
    if missing:
        if os.environ.get("VLNKIT_REQUIRE_BROWSER") == "1":
            pytest.fail(f"browser tests required but {missing}")
        pytest.skip(f"browser tests skipped: {missing}")
    browser = headless_chromium(*WINDOW)
    yield browser
    browser.quit()


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Site:
    world = tiny_world(tmp_path_factory.mktemp("browser_world"))
    subs = baseline_submissions(world, tmp_path_factory.mktemp("browser_subs"))
    return Site(open_view(subs, EPISODES, world=world))


@pytest.fixture(scope="module")
def served(site: Site) -> Iterator[str]:
    server = make_server(site, 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield url_of(server)
    server.shutdown()
    server.server_close()


@pytest.fixture(scope="module")
def exported(site: Site, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exported")
    export_site(site, out, progress=False)
    return out


def _js(driver: Any, script: str) -> Any:
    return driver.execute_script(script)


def _until(driver: Any, script: str, timeout: float = 10.0) -> Any:
    """Poll a script until it returns something truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = _js(driver, script)
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for: {script}")


def _not_blank(driver: Any) -> np.ndarray:
    """The window's screenshot, checked to be the window's size and to hold a real picture."""
    shot = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"))
    height, width = shot.shape[:2]
    assert (width, height) == tuple(_js(driver, "return [window.innerWidth, window.innerHeight]"))
    assert width >= WINDOW[0] * 0.9 and height >= WINDOW[1] * 0.7
    colours = len(np.unique(shot.reshape(-1, 3)[::7], axis=0))
    assert shot.std() > 20 and colours > 50, (shot.std(), colours)
    return shot


def _step_forward(driver: Any, times: int) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    slider = driver.find_element(By.ID, "step")
    for _ in range(times):
        slider.send_keys(Keys.ARROW_RIGHT)


def _walk_an_episode(driver: Any, site: Site) -> None:
    """From the table: click the first episode, move the slider 3 steps, check what the page shows."""
    from selenium.webdriver.common.by import By

    rows = driver.find_elements(By.CSS_SELECTOR, "#episodes tbody tr")
    assert len(rows) == len(site.data.episodes)
    first = site.data.episodes[0]
    rows[0].find_element(By.CSS_SELECTOR, "a").click()
    wait_ready(driver, "episode")
    assert driver.find_element(By.CSS_SELECTOR, "#instruction .full").text == first.instruction.strip()
    walked = len(site.data.runs[0].trajectories[first.instr_id])
    assert _js(driver, "return document.getElementById('done-0').points.length") == 1
    _step_forward(driver, 3)
    assert _js(driver, "return document.body.dataset.step") == "3"
    assert "step 3 of" in driver.find_element(By.ID, "step-label").text
    assert _js(driver, "return document.getElementById('done-0').points.length") == min(4, walked)
    assert f"#/episode/{first.instr_id}?step=3" in driver.current_url
    _until(driver, "const p = document.getElementById('pano'); return p && p.complete && p.naturalWidth")
    assert "objects seen" in driver.find_element(By.ID, "objects").text


def test_served_table_episode_and_slider(driver: Any, served: str, site: Site) -> None:
    driver.get(served)
    wait_ready(driver, "table")
    summary = driver.find_element("id", "summary").text
    assert "num_episodes" in summary and "shortest" in summary and "random" in summary
    _not_blank(driver)
    _walk_an_episode(driver, site)
    _not_blank(driver)


def test_exported_files_open_without_a_server(driver: Any, exported: Path, site: Site) -> None:
    driver.get((exported / "index.html").as_uri())
    wait_ready(driver, "table")
    _not_blank(driver)
    _walk_an_episode(driver, site)
    _not_blank(driver)


def test_step_records_show_at_their_step(driver: Any, served: str, site: Site) -> None:
    episode = site.data.episodes[1].instr_id
    driver.get(f"{served}#/episode/{episode}?run=1&step=2")
    wait_ready(driver, "episode")
    assert driver.find_element("id", "scores").text.split()[0] == "forward"  # the larger score first
    expected = site.data.runs[1].steps[episode][2]
    assert expected is not None and driver.find_element("id", "notes").text == expected["notes"]


def test_the_url_reproduces_sorting_and_filters(driver: Any, served: str, site: Site) -> None:
    random_run = site.data.runs[1]
    ne = {e.instr_id: random_run.scores[e.instr_id].ne for e in site.data.episodes}
    driver.get(f"{served}#/?sort=1.ne&dir=desc")
    wait_ready(driver, "table")
    ids = _js(driver, "return [...document.querySelectorAll('#episodes tbody tr')].map(r => r.dataset.id)")
    assert [ne[i] for i in ids] == sorted(ne.values(), reverse=True)
    driver.get(f"{served}#/?run=1&ok=0")
    wait_ready(driver, "table")
    failed = sum(1 for s in random_run.scores.values() if not s.sr)
    assert driver.find_element("id", "count").text == f"{failed} of {len(ne)} episodes shown"
    driver.get(f"{served}#/?run=0&ok=1&run2=1&ok2=0")  # where the first run succeeds and the second fails
    wait_ready(driver, "table")
    ids = _js(driver, "return [...document.querySelectorAll('#episodes tbody tr')].map(r => r.dataset.id)")
    shortest = site.data.runs[0]
    assert ids == [e.instr_id for e in site.data.episodes
                   if shortest.scores[e.instr_id].sr and not random_run.scores[e.instr_id].sr]
    driver.get(f"{served}#/?run=1&ok=0")
    wait_ready(driver, "table")
    driver.find_element("css selector", "th[data-sort='0.tl']").click()
    _until(driver, "return location.hash.includes('sort=0.tl') && document.body.dataset.ready === 'table'")
    assert "ok=0" in driver.current_url  # the filter stays in the URL while sorting


def test_errors_are_pages_not_blank_screens(driver: Any, served: str, exported: Path, tmp_path: Path,
                                            site: Site) -> None:
    driver.get(f"{served}#/episode/no_such_episode")
    _until(driver, "return document.body.dataset.ready === 'error'")
    text = driver.find_element("id", "error").text
    assert f"Episode no_such_episode is not among the {len(site.data.episodes)} episodes" in text
    broken = tmp_path / "broken"
    shutil.copytree(exported, broken)
    scan = site.data.episodes[0].scan
    (broken / "data" / "scans" / f"{scan}.js").unlink()  # an export copied in part
    driver.get((broken / "index.html").as_uri() + f"#/episode/{site.data.episodes[0].instr_id}")
    _until(driver, "return document.body.dataset.ready === 'error'")
    assert f"Could not load data/scans/{scan}.js" in driver.find_element("id", "error").text
    _not_blank(driver)


@pytest.mark.realdata
def test_real_baselines_on_fgr2r_val_seen(driver: Any, data_root: Path, tmp_path: Path) -> None:
    baselines = data_root / "r2r_baselines"
    subs = [baselines / f"val_seen_{a}_agent.json" for a in ("shortest", "stop", "random")]
    view = open_view(subs, data_root / "fgr2r" / "FGR2R_val_seen.json",
                     connectivity=data_root / "mp3d" / "connectivity", objects=data_root / "reverie" / "BBox")
    export_site(Site(view), tmp_path / "real", progress=False)
    driver.get((tmp_path / "real" / "index.html").as_uri())
    wait_ready(driver, "table")
    assert _js(driver, "return document.querySelectorAll('#episodes tbody tr').length") == len(view.episodes)
    episode = next(e for e in view.episodes if e.sub_instructions)
    last = len(view.runs[0].trajectories[episode.instr_id]) - 1
    driver.get((tmp_path / "real" / "index.html").as_uri() + f"#/episode/{episode.instr_id}?step=0")
    wait_ready(driver, "episode")
    active = "return [...document.querySelectorAll('.sub.active')].map(s => s.dataset.k)"
    assert _js(driver, active) == ["0"]  # at the start: the first sub-instruction
    _step_forward(driver, last)
    assert _js(driver, active) == [str(len(episode.sub_instructions) - 1)]  # at the goal: the last one
    assert "objects seen" in driver.find_element("id", "objects").text
    _not_blank(driver)
    driver.get((tmp_path / "real" / "index.html").as_uri() + "#/episode/5593_0")  # scan vyrNrziPKCB: 2 floors
    wait_ready(driver, "episode")
    from selenium.webdriver.support.select import Select

    Select(driver.find_element("id", "floor")).select_by_value("1")
    assert driver.find_element("id", "level").text.startswith("showing floor 1 (z ~ 5")
    assert "floor=1" in driver.current_url
    faded = "return document.querySelectorAll('#map circle.node.off').length"
    assert 0 < _js(driver, faded) < _js(driver, "return document.querySelectorAll('#map circle.node').length")

"""vlnkit view without a browser: what it scores, serves and exports, and how it refuses bad input."""

from __future__ import annotations

import io
import json
import re
import shutil
import socket
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from vlnkit.cli.main import app
from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import read_submission
from vlnkit.errors import ConfigError, DataFormatError, SubmissionError, UnknownScanError
from vlnkit.evaluation import ScoreConfig, score_submission
from vlnkit.io import read_json, write_json
from vlnkit.scenes import Scenes
from vlnkit.viewer.config import ViewConfig
from vlnkit.viewer.inputs import open_view
from vlnkit.viewer.payload import floor_levels, scan_payload, visited_viewpoints
from vlnkit.viewer.server import make_server, request_path, url_of
from vlnkit.viewer.site import Site, export_site
from vlnkit.viewer.testing import EPISODES, baseline_submissions, tiny_world


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_world(tmp_path_factory.mktemp("viewer_world"))


@pytest.fixture(scope="module")
def subs(world: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return baseline_submissions(world, tmp_path_factory.mktemp("viewer_subs"))


@pytest.fixture(scope="module")
def site(world: Path, subs: list[Path]) -> Site:
    return Site(open_view(subs, EPISODES, world=world))


@pytest.fixture
def served(site: Site) -> Iterator[str]:
    server = make_server(site, 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield url_of(server)
    server.shutdown()
    server.server_close()


def _data(script: bytes) -> dict:
    """The JSON value a data file hands to vlnkit.receive."""
    text = script.decode()
    assert text.startswith("vlnkit.receive(") and text.rstrip().endswith(");")
    return json.loads(text[text.index(",") + 1 : text.rstrip().rindex(")")])


def test_summaries_are_what_vlnkit_score_gives(site: Site, world: Path, subs: list[Path]) -> None:
    index = _data(site.get("data/index.js") or b"")
    episodes = load_episodes(world / EPISODES)
    for run, path in zip(index["runs"], subs, strict=True):
        _, summary = score_submission(read_submission(path), episodes, Scenes(world / "connectivity"),
                                      ScoreConfig())
        assert run["summary"] == summary
    assert index["episodes"]["id"] == [e.instr_id for e in episodes]
    assert index["scores"][0]["sr"] == [1.0] * len(episodes)  # the shortest agent always arrives


def test_scan_payload_has_trajectories_and_step_records(site: Site) -> None:
    scan = site.scans[0]
    payload = _data(site.get(f"data/scans/{scan}.js") or b"")
    episode = next(iter(payload["episodes"].values()))
    shortest, random_run = episode["runs"]
    assert [payload["viewpoints"][i] for i, _, _ in shortest["traj"]][-1] == payload["viewpoints"][
        episode["path"][-1]]  # the shortest agent stops at the goal
    assert shortest["steps"] is None and len(random_run["steps"]) == len(random_run["traj"])
    assert random_run["steps"][0]["scores"] == {"forward": 1.0, "stop": 0.0}
    assert all(0 <= j < len(episode["path"]) for j in random_run["near"])
    assert payload["panoramas"] and payload["objects"]  # a world has rendered views and object boxes


def test_map_pixels_land_on_the_plan_pictures_viewpoints(site: Site, world: Path) -> None:
    scan = site.scans[0]
    payload = _data(site.get(f"data/scans/{scan}.js") or b"")
    plan = np.asarray(Image.open(io.BytesIO(site.get(f"img/plan/{scan}_0.png") or b"")))
    assert plan.shape[1::-1] == (payload["levels"][0]["width"], payload["levels"][0]["height"])
    dots = [p for p, level in zip(payload["px"], payload["level"], strict=True) if p and level == 0]
    hits = [(plan[round(v), round(u)] == (40, 40, 200)).all() for u, v in dots]  # plan_picture's dot colour
    assert len(dots) > 3 and all(hits)


def test_export_writes_every_file_and_a_panorama_per_visited_viewpoint(site: Site, tmp_path: Path) -> None:
    count = export_site(site, tmp_path / "out", progress=False)
    files = sorted(p.relative_to(tmp_path / "out").as_posix() for p in (tmp_path / "out").rglob("*")
                   if p.is_file())
    assert count == len(files) and "index.html" in files and "data/index.js" in files
    panoramas = [f for f in files if f.startswith("img/pano/")]
    payload = scan_payload(site.data, site.scans[0], site.house(site.scans[0]))
    visited = {payload["viewpoints"][s[0]] for ep in payload["episodes"].values() for r in ep["runs"]
               for s in r["traj"]}
    assert {f"img/pano/{site.scans[0]}/{vp}.png" for vp in visited} <= set(panoramas)
    strip = Image.open(tmp_path / "out" / panoramas[0])
    assert strip.height == ViewConfig().panorama_height and np.asarray(strip).std() > 5  # not blank


def test_server_serves_the_site_and_refuses_other_paths(served: str) -> None:
    with urllib.request.urlopen(served) as page:
        assert b"app.js" in page.read() and page.headers["Content-Type"].startswith("text/html")
    with urllib.request.urlopen(served + "data/index.js") as data:
        assert data.read().startswith(b"vlnkit.receive(")
    for bad in ("nope.js", "../../etc/passwd", "data/scans/unknown.js"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(served + bad)
        assert err.value.code == 404
    assert request_path("/%2e%2e/x") == "x" and request_path("/") == "index.html"


def test_the_cli_serves_until_stopped(world: Path, subs: list[Path]) -> None:
    command = [sys.executable, "-m", "vlnkit.cli.main", "view", *map(str, subs), "--episodes", str(EPISODES),
               "--world", str(world), "--port", "0"]
    with subprocess.Popen(command, stderr=subprocess.PIPE, text=True) as process:
        try:
            line = process.stderr.readline() if process.stderr else ""
            found = re.search(r"12 episodes of shortest, random at (http://127\.0\.0\.1:\d+/)", line)
            assert found, line
            with urllib.request.urlopen(found[1] + "data/index.js", timeout=30) as data:
                assert data.read().startswith(b'vlnkit.receive("index", ')
        finally:
            process.terminate()
    assert process.returncode is not None


def test_a_port_in_use_is_a_named_error(site: Site, world: Path, subs: list[Path]) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=rf"--port {port}: 127.0.0.1:{port} is already in use"):
            make_server(site, port)
        said = CliRunner().invoke(app, ["view", str(subs[0]), "--episodes", str(EPISODES), "--world",
                                        str(world), "--port", str(port)])
        assert said.exit_code == 2 and f"127.0.0.1:{port} is already in use" in said.output


def test_a_submission_for_other_episodes_names_both_files(world: Path, subs: list[Path],
                                                          tmp_path: Path) -> None:
    other = tmp_path / "other.json"
    write_json(other, [{"instr_id": "9999_0", "trajectory": [["x", 0.0, 0.0]]}])
    with pytest.raises(SubmissionError, match=r"other\.json.*not in the episodes.*R2R_val_unseen\.json"):
        open_view([subs[0], other], EPISODES, world=world)


def test_a_missing_scan_names_the_episode_and_the_file(world: Path, subs: list[Path], tmp_path: Path) -> None:
    records = read_json(world / EPISODES)
    records[0]["scan"] = "no_such_scan"
    episodes = tmp_path / "R2R_val_unseen.json"
    write_json(episodes, records)
    with pytest.raises(UnknownScanError, match=r"R2R_val_unseen\.json: record \d+_0: field 'scan': scan "
                                               r"'no_such_scan' is not available \(no .*no_such_scan"):
        open_view(subs, episodes, world=world)


def test_bad_step_records_name_file_record_and_field(world: Path, subs: list[Path], tmp_path: Path) -> None:
    records = read_json(subs[1])
    records[2]["steps"][1]["scores"]["stop"] = "high"
    bad = tmp_path / "bad_scores.json"
    write_json(bad, records)
    expected = r"bad_scores\.json: record 2: field 'steps\[1\]\.scores\[stop\]': expected a number, got str"
    with pytest.raises(DataFormatError, match=expected):
        open_view([bad], EPISODES, world=world)
    records = read_json(subs[1])
    records[0]["steps"] = records[0]["steps"][:-1]
    write_json(bad, records)
    with pytest.raises(DataFormatError, match=r"record 0: field 'steps': expected a list of \d+ step rec"):
        open_view([bad], EPISODES, world=world)


def test_continuous_submissions_are_refused_by_name(world: Path, tmp_path: Path) -> None:
    continuous = tmp_path / "ce.json"
    write_json(continuous, {"1": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "stop": True}]})
    with pytest.raises(SubmissionError, match=r"ce\.json: a continuous \(VLN-CE\) submission"):
        open_view([continuous], EPISODES, world=world)


def test_a_bad_annotation_file_becomes_an_error_page_not_a_crash(world: Path, subs: list[Path],
                                                                  tmp_path: Path) -> None:
    copy = tmp_path / "world"
    shutil.copytree(world, copy)
    site = Site(open_view(subs, EPISODES, world=copy))
    scan = site.scans[0]
    payload = scan_payload(site.data, scan, site.house(scan))
    broken = copy / "reverie" / "BBox" / f"{scan}_{visited_viewpoints(payload)[0]}.json"
    broken.write_text("{not json")
    fresh = Site(open_view(subs, EPISODES, world=copy))
    script = (fresh.get(f"data/scans/{scan}.js") or b"").decode()
    assert script.startswith(f'vlnkit.fail("scan:{scan}", ') and broken.name in script
    assert fresh.get("data/index.js") is not None  # the table still works


def test_floor_levels_follow_spans_not_gaps() -> None:
    z = np.array([0.7, 1.5, 1.6, 2.2, 2.7, 3.6, 4.4, 5.0, 5.1, 8.5])  # stairs fill the gap between floors
    assert floor_levels(z).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, 2]


def test_cli_exports_and_reports_bad_input(world: Path, subs: list[Path], tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "site"
    done = runner.invoke(app, ["view", *map(str, subs), "--episodes", str(EPISODES), "--world", str(world),
                               "--export", str(out), "--no-panoramas"])
    assert done.exit_code == 0, done.output
    assert (out / "index.html").is_file() and not (out / "img" / "pano").exists()
    refused = runner.invoke(app, ["view", str(subs[0]), "--episodes", str(EPISODES), "--world", str(world),
                                  "--connectivity", str(world / "connectivity"), "--export", str(out)])
    assert refused.exit_code == 2 and "not both" in refused.output

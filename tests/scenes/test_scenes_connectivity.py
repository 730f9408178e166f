"""Connectivity files: parsing, validation errors, the verified disk cache, real-graph facts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vlnkit.errors import DataFormatError, UnknownScanError, UnknownViewpointError
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity


def _toy(directory: Path, spacing: float = 2.0) -> Path:
    pos = np.array([[0, 0, 1.5], [spacing, 0, 1.5], [2 * spacing, 0, 1.5]], dtype=float)
    unob = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    return write_connectivity(directory, "toy", connectivity_records(["a", "b", "c"], pos, unob))


def test_distances_next_hops_and_paths(tmp_path: Path) -> None:
    _toy(tmp_path)
    g = Scenes(tmp_path, cache=False)["toy"]
    assert g.distances.tolist() == [[0, 2, 4], [2, 0, 2], [4, 2, 0]]
    assert g.shortest_path(0, 2) == [0, 1, 2] and g.next_hop[0, 2] == 1
    assert g.has_edge(0, 1) and not g.has_edge(0, 2) and g.edge_weight(1, 2) == 2.0
    with pytest.raises(UnknownViewpointError, match="'zz' is not in scan 'toy'"):
        g.idx("zz")


def test_cache_is_used_and_rebuilt_when_the_source_changes(tmp_path: Path) -> None:
    conn, cache = tmp_path / "conn", tmp_path / "cache"
    _toy(conn)
    assert Scenes(conn, cache_dir=cache)["toy"].distances[0, 2] == 4.0
    cached = list((cache / "navgraphs").glob("toy-*.npz"))
    assert len(cached) == 1
    _toy(conn, spacing=3.0)  # same scan, new bytes: the old cache entry must not be trusted
    assert Scenes(conn, cache_dir=cache)["toy"].distances[0, 2] == 6.0


def test_corrupted_cache_is_ignored(tmp_path: Path) -> None:
    conn, cache = tmp_path / "conn", tmp_path / "cache"
    _toy(conn)
    Scenes(conn, cache_dir=cache)["toy"]
    for f in (cache / "navgraphs").glob("*.npz"):
        f.write_bytes(b"not an npz")
    assert Scenes(conn, cache_dir=cache)["toy"].distances[0, 2] == 4.0


def test_unknown_scan(tmp_path: Path) -> None:
    _toy(tmp_path)
    with pytest.raises(UnknownScanError, match="scan 'nope' has no connectivity file"):
        Scenes(tmp_path, cache=False)["nope"]


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d[1].pop("pose"), r"record 1: field 'pose': missing field"),
        (lambda d: d[0].update(included="yes"), r"record 0: field 'included': expected true/false"),
        (lambda d: d[2].update(unobstructed=[True]), r"record 2: field 'unobstructed': expected 3 flags"),
        (lambda d: d[0].update(pose=[0.0] * 15), r"record 0: field 'pose': expected 16 numbers"),
        (lambda d: d[1].update(image_id="a"), r"viewpoint 'a' appears twice"),
    ],
)
def test_malformed_records(tmp_path: Path, mutate, match: str) -> None:
    path = _toy(tmp_path)
    data = json.loads(path.read_text())
    mutate(data)
    path.write_text(json.dumps(data))
    with pytest.raises(DataFormatError, match=match):
        Scenes(tmp_path, cache=False)["toy"]


def test_truncated_file(tmp_path: Path) -> None:
    path = _toy(tmp_path)
    path.write_text(path.read_text()[:100])
    with pytest.raises(DataFormatError, match=r"toy_connectivity.json: malformed JSON"):
        Scenes(tmp_path, cache=False)["toy"]


@pytest.mark.realdata
def test_real_graph_facts(real_scenes) -> None:
    graphs = [real_scenes[s] for s in real_scenes]
    assert len(graphs) == 90
    assert sum(g.num_viewpoints for g in graphs) == 10_800
    assert sum(int(g.included.sum()) for g in graphs) == 10_567
    assert sum(g.num_edges for g in graphs) == 21_468
    g = real_scenes["17DRP5sb8fy"]
    j = int(np.flatnonzero(np.diff(g.indptr))[0])  # first viewpoint with an edge
    i = int(g.neighbors(j)[0])
    assert g.edge_weight(j, i) == pytest.approx(float(np.linalg.norm(g.positions[i] - g.positions[j])))

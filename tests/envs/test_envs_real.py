"""Envs on the real Matterport scans and R2R val_seen, against independent re-computations."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlnkit.datasets.episode import Episode
from vlnkit.envs import (
    EnvConformance,
    LowLevelEnv,
    ObjectObservation,
    PanoramicEnv,
    compile_tables,
    lowlevel_teacher,
    panoramic_teacher,
)
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations

pytestmark = pytest.mark.realdata
NAV_SCANS = ["2azQ1b91cZZ", "8194nk5LbLH", "17DRP5sb8fy", "zsNo4HB9uLZ", "e9zR4mvMWw7"]


def load_r2r(path: Path) -> list[Episode]:
    """R2R records -> one Episode per instruction (read here with json, not vlnkit.datasets)."""
    return [
        Episode(instr_id=f"{r['path_id']}_{k}", scan=r["scan"], instruction=text, heading=r["heading"],
                path=tuple(r["path"]), goal=r["path"][-1], path_id=r["path_id"], instr_index=k)
        for r in json.loads(path.read_text()) for k, text in enumerate(r["instructions"])
    ]


@pytest.fixture(scope="module")
def val_seen(data_root: Path) -> list[Episode]:
    return load_r2r(data_root / "r2r" / "R2R_val_seen.json")


RawScan = tuple[list[str], list[tuple[float, float, float]], list[bool], list[list[bool]]]


def raw_scan(connectivity_dir: Path, scan: str) -> RawScan:
    """Viewpoint ids, positions, included flags and unobstructed rows straight from the file."""
    data = json.loads((connectivity_dir / f"{scan}_connectivity.json").read_text())
    ids = [r["image_id"] for r in data]
    pos = [(r["pose"][3], r["pose"][7], r["pose"][11]) for r in data]
    return ids, pos, [r["included"] for r in data], [r["unobstructed"] for r in data]


def mattersim_navigable(pos: list[Any], included: list[bool], unobstructed: list[list[bool]], i: int,
                        heading: float, elevation: float) -> list[tuple[int, float, float, float]]:
    """MatterSim's navigableLocations, re-derived from the recorded rules one viewpoint at a time."""
    cam_x, cam_y = math.sin(heading), math.cos(heading)
    found = []
    for j in range(len(pos)):
        if not (unobstructed[i][j] and included[j]):
            continue
        dx, dy, dz = (pos[j][a] - pos[i][a] for a in range(3))
        flat = math.sqrt(dx * dx + dy * dy)
        tx, ty = dx / flat, dy / flat
        if cam_x * tx + cam_y * ty >= math.cos(math.radians(40)):
            rel_h = math.atan2(tx * cam_y - ty * cam_x, tx * cam_x + ty * cam_y)
            rel_e = math.atan2(dz, flat) - elevation
            found.append((j, rel_h, rel_e, math.sqrt(dx * dx + dy * dy + dz * dz)))
    found.sort(key=lambda f: math.sqrt(f[1] ** 2 + f[2] ** 2))  # stable: file order on ties
    return [(i, 0.0, 0.0, 0.0), *found]


def lowlevel_observations(env: LowLevelEnv, heading: int, elevation: int) -> dict[str, Any]:
    """Observations with every viewpoint of the env's scan at one camera pose."""
    n = env.batch_size
    env.reset(options={"starts": np.arange(n), "heading_indices": np.full(n, heading)})
    obs = env.observe()
    if elevation != 1:
        obs, *_ = env.step(np.tile([0, 0, elevation - 1], (n, 1)))
    return obs


@pytest.mark.parametrize("scan", NAV_SCANS)
def test_navigable_locations_match_mattersim_rules(
    real_scenes: Scenes, connectivity_dir: Path, scan: str
) -> None:
    ids, pos, included, unobstructed = raw_scan(connectivity_dir, scan)
    env = LowLevelEnv(real_scenes, [], len(ids), scans=[scan])
    checked = 0
    for h in range(12):
        for e in range(3):
            obs = lowlevel_observations(env, h, e)
            assert (obs["heading"] == h * (math.pi / 6)).all() and (obs["view_index"] == e * 12 + h).all()
            for i in range(len(ids)):
                heading, elevation = h * (math.pi / 6), (e - 1) * (math.pi / 6)
                want = mattersim_navigable(pos, included, unobstructed, i, heading, elevation)
                n = int(obs["navigable_count"][i])
                got = obs["navigable_viewpoint"][i, :n].tolist()
                assert got == [w[0] for w in want], (scan, ids[i], h, e)
                assert (obs["navigable_viewpoint"][i, n:] == -1).all()
                for col, key in ((1, "rel_heading"), (2, "rel_elevation"), (3, "distance")):
                    np.testing.assert_allclose(obs[f"navigable_{key}"][i, :n], [w[col] for w in want],
                                               rtol=0, atol=1e-12)
                checked += 1
    assert checked == 36 * len(ids)


def envdrop_candidates(pos: list[Any], included: list[bool], unobstructed: list[list[bool]], i: int
                       ) -> dict[int, int]:
    """EnvDrop's make_candidate: over the 36 views, each neighbour's closest view (first on ties)."""
    best: dict[int, tuple[float, int]] = {}
    for ix in range(36):
        heading, elevation = (ix % 12) * (math.pi / 6), (ix // 12 - 1) * (math.pi / 6)
        for j, rel_h, rel_e, _ in mattersim_navigable(pos, included, unobstructed, i, heading, elevation)[1:]:
            d = math.sqrt(rel_h**2 + rel_e**2)
            if j not in best or d < best[j][0]:
                best[j] = (d, ix)
    return {j: ix for j, (_, ix) in best.items()}


@pytest.mark.parametrize("scan", NAV_SCANS[:3])
def test_panoramic_candidates_match_envdrop(real_scenes: Scenes, connectivity_dir: Path, scan: str) -> None:
    ids, pos, included, unobstructed = raw_scan(connectivity_dir, scan)
    tables = compile_tables(real_scenes, [scan])
    for i in range(len(ids)):
        want = envdrop_candidates(pos, included, unobstructed, i)
        n = int(tables.cand_count[i])
        got = dict(zip(tables.cand_viewpoint[i, :n].tolist(), tables.cand_view[i, :n].tolist(), strict=True))
        assert got == want, (scan, ids[i])
        assert list(got) == list(want), "candidate order is EnvDrop's insertion order"


def test_panoramic_teacher_follows_shortest_paths(real_scenes: Scenes, val_seen: list[Episode]) -> None:
    env = PanoramicEnv(real_scenes, val_seen, len(val_seen))
    env.reset()
    for _ in range(env.config.max_steps):
        if env.done.all():
            break
        env.step(panoramic_teacher(env))
    assert env.done.all() and (env.viewpoint == env.goal).all()
    for ep, traj in zip(val_seen, env.trajectories(), strict=True):
        graph = real_scenes[ep.scan]
        vps = [graph.idx(v) for v, _, _ in traj["trajectory"]]
        assert traj["instr_id"] == ep.instr_id
        assert vps[0] == graph.idx(ep.start) and vps[-1] == graph.idx(ep.goal)
        length = sum(graph.edge_weight(a, b) for a, b in itertools.pairwise(vps))
        assert length == pytest.approx(graph.distances[vps[0], vps[-1]], abs=1e-9)


def test_lowlevel_teacher_replays_the_official_shortest_agent(
    real_scenes: Scenes, val_seen: list[Episode], data_root: Path
) -> None:
    official = json.loads((data_root / "r2r_baselines" / "val_seen_shortest_agent.json").read_text())
    by_id = {t["instr_id"]: t["trajectory"] for t in official}
    env = LowLevelEnv(real_scenes, val_seen, len(val_seen), max_steps=200)
    env.reset()
    while not env.done.all():
        _, _, terminated, truncated, _ = env.step(lowlevel_teacher(env))
    assert terminated.all() and not truncated.any() and (env.viewpoint == env.goal).all()
    mine = env.trajectories()
    assert len(mine) == len(by_id) == 1021
    # Exact, floats included: the oracle's turns land on k * pi/6 just as vlnkit reports them.
    assert all(t["trajectory"] == by_id[t["instr_id"]] for t in mine)


class TestPanoramicRealConformance(EnvConformance):
    @pytest.fixture(autouse=True)
    def _setup(self, real_scenes: Scenes, val_seen: list[Episode]) -> None:
        self.scenes = real_scenes
        self.episodes = [ep for ep in val_seen if ep.scan == "17DRP5sb8fy"][:6]

    def make_env(self) -> PanoramicEnv:
        return PanoramicEnv(self.scenes, self.episodes, 6, max_steps=6)


class TestLowLevelRealConformance(TestPanoramicRealConformance):
    def make_env(self) -> LowLevelEnv:  # type: ignore[override]
        return LowLevelEnv(self.scenes, self.episodes, 6, max_steps=6)


def test_object_observation_on_reverie_boxes(real_scenes: Scenes, data_root: Path) -> None:
    annotations = ObjectAnnotations(data_root / "reverie" / "BBox")
    builder = ObjectObservation(annotations)
    env = PanoramicEnv(real_scenes, [], 4, scans=["17DRP5sb8fy"], builders=[builder])
    tables = env.tables
    starts = tables.start_viewpoints()[:4]
    obs, _ = env.reset(options={"starts": starts, "heading_indices": [0, 3, 6, 9]})
    vocab = builder.vocabulary
    for b, g in enumerate(starts.tolist()):
        objects = annotations.objects("17DRP5sb8fy", tables.viewpoint_ids[g])
        for ix in range(36):
            want = sorted(o.name for o in objects if ix in o.view_indices)
            n = int(obs["view_object_count"][b, ix])
            assert sorted(vocab[i] for i in obs["view_object_names"][b, ix, :n]) == want
            assert (obs["view_object_names"][b, ix, n:] == 0).all()
        for k in range(int(obs["candidate_count"][b])):
            ix = int(obs["candidate_view_index"][b, k])
            n = int(obs["candidate_object_count"][b, k])
            assert n == obs["view_object_count"][b, ix]
            names = obs["candidate_object_names"][b, k]
            np.testing.assert_array_equal(names, obs["view_object_names"][b, ix])
    assert obs["view_object_count"].sum() > 0


def test_tables_of_all_scans(real_scenes: Scenes) -> None:
    tables = compile_tables(real_scenes, list(real_scenes))
    assert tables.num_viewpoints == 10800 and tables.max_candidates >= 1
    real = tables.cand_viewpoint >= 0  # (V, K)
    assert (real.sum(axis=1) == tables.cand_count).all()
    assert ((tables.cand_view >= 0) & (tables.cand_view < 36))[real].all()
    assert (tables.cand_view[~real] == -1).all()
    for s, graph in enumerate(tables.graphs):  # candidates of included viewpoints = graph neighbours
        offset = int(tables.scan_offsets[s])
        for i in np.flatnonzero(graph.included)[:20]:
            cands = tables.cand_viewpoint[offset + i, : tables.cand_count[offset + i]] - offset
            assert sorted(cands.tolist()) == graph.neighbors(i).tolist()
    assert (tables.nav_slot[..., 0] == tables.max_candidates).all()  # index 0: where the agent stands


def _step_outputs(env: PanoramicEnv | LowLevelEnv, actions: np.ndarray, row: int) -> list[Any]:
    """Agent ``row``'s share of one step: observation arrays, reward, flags, distance."""
    obs, reward, terminated, truncated, info = env.step(actions)
    arrays = [np.asarray(v)[row] if not isinstance(v, list) else v[row] for _, v in sorted(obs.items())]
    return [*arrays, reward[row], terminated[row], truncated[row], info["distance"][row]]


def _moving(env: PanoramicEnv | LowLevelEnv, rng: np.random.Generator) -> np.ndarray:
    """Random actions that never STOP."""
    obs, u = env.observe(), rng.random((env.batch_size, 3))
    if isinstance(env, PanoramicEnv):
        return np.maximum((u[:, 0] * obs["candidate_count"]).astype(np.int64), 0)
    index = (u[:, 0] * obs["navigable_count"]).astype(np.int64)  # (B,) 0 = stay
    return np.concatenate([index[:, None], (u[:, 1:] * 3).astype(np.int64) - 1], axis=1)


@pytest.mark.parametrize("cls", [PanoramicEnv, LowLevelEnv])
def test_batch_of_one_steps_like_the_batched_path(
    real_scenes: Scenes, val_seen: list[Episode], cls: type[PanoramicEnv | LowLevelEnv]
) -> None:
    """B = 1 (and a one-agent reset) takes a scalar path; agent 0 of a B = 3 batch must live the same life."""
    episodes = [ep for ep in val_seen if ep.scan == "17DRP5sb8fy"][:8]
    one, three = cls(real_scenes, episodes, 1, max_steps=12), cls(real_scenes, episodes, 3, max_steps=12)
    rng = np.random.default_rng(0)
    pool = one.tables.start_viewpoints()
    for k, ep in enumerate(episodes):  # each run to its end: STOP, truncation, and steps after both
        if k % 2:  # episodes, and random starts (goal unknown, no text) in turn
            one.reset(options={"episodes": [ep]})
            three.reset(options={"episodes": [ep, *episodes[:2]]})
        else:
            starts, heads = pool[rng.integers(0, len(pool), 3)], rng.integers(0, 12, 3)
            one.reset(options={"starts": starts[:1], "heading_indices": heads[:1]})
            three.reset(options={"starts": starts, "heading_indices": heads})
        for _ in range(16):
            actions = three.actions_from_uniform(rng.random((3, 3)))
            if rng.random() < 0.8:  # mostly moves, so that some agents run out of steps
                actions = _moving(three, rng)
            a, b = _step_outputs(one, actions[:1], 0), _step_outputs(three, actions, 0)
            for x, y in zip(a, b, strict=True):
                assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=np.asarray(x).dtype.kind == "f")
        assert one.trajectories()[0] == three.trajectories()[0]



class TestPanoramaObjectsRealConformance(TestPanoramicRealConformance):
    """The per-object builder over REVERIE boxes (a fixed name feature: no GloVe needed here)."""

    @pytest.fixture(autouse=True)
    def _objects(self, data_root: Path) -> None:
        self.annotations = ObjectAnnotations(data_root / "reverie" / "BBox")

    def builder(self) -> Any:
        from vlnkit.envs.object_instances import PanoramaObjectObservation

        def vectors(names: Any) -> np.ndarray:
            return np.stack([np.full(4, len(n), dtype=np.float32) for n in names])

        return PanoramaObjectObservation(self.annotations, max_objects=8, name_vectors=vectors)

    def make_env(self) -> PanoramicEnv:
        return PanoramicEnv(self.scenes, self.episodes, 6, max_steps=6, builders=[self.builder()])


class TestNoisyPanoramaObjectsRealConformance(TestPanoramaObjectsRealConformance):
    """The noisy-detector transform over the per-object builder (drop, confuse and jitter all on)."""

    def builder(self) -> Any:
        from vlnkit.envs.object_noise import DetectorNoiseConfig, NoisyObjectObservation

        noise = DetectorNoiseConfig(drop=0.3, confuse=0.3, jitter=0.2, seed=1)
        return NoisyObjectObservation(super().builder(), noise)

"""Build a procedural world on disk in the same formats as the real data (``vlnkit world build``).

Layout of ``DIR``::

    world.json                          manifest: version, seed, config, houses per split, counts
    houses/{scan}.json                  the geometry (for renders, maps and continuous motion)
    connectivity/{scan}_connectivity.json, scans.txt     Matterport nav-graphs
    r2r/R2R_{train,val_seen,val_unseen,test}.json        R2R episodes (test: start only)
    reverie/REVERIE_{train,val_seen,val_unseen}.json     goal-only episodes with a target object
    reverie/BBox/{scan}_{viewpoint}.json                 objects seen in each of the 36 views
    regions/{scan}.json                 the room type of every viewpoint (scenes.regions)
    r2r_ce/{split}/{split}.json.gz, {split}_gt.json.gz   VLN-CE episodes and oracle actions
    features/efficientnet_lite0.h5      {scan}_{viewpoint} -> (36, 1280) float32

Every file is written atomically. A house is finished once its marker ``.build/{scan}.json``
is written (after its renders and features); rerunning an interrupted build skips finished
houses and redoes the rest, then rewrites the dataset files, which depend only on the seed.
Each house's features wait in ``.build/features/{scan}.npy`` until they are merged into the
HDF5 file; the parts are deleted then (a rerun reads finished houses back from the HDF5 file).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from vlnkit.datasets.episode import Episode
from vlnkit.datasets.r2r import write_r2r
from vlnkit.datasets.r2r_ce import Vocabulary, write_r2r_ce, write_r2r_ce_gt
from vlnkit.datasets.reverie import write_reverie
from vlnkit.errors import ConfigError
from vlnkit.io import atomic_open, read_json, write_json
from vlnkit.scenes.connectivity import connectivity_path, parse_connectivity
from vlnkit.scenes.graph import NavGraph
from vlnkit.scenes.paths import sample_paths
from vlnkit.scenes.procedural.coords import storey_of
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House
from vlnkit.scenes.procedural.navgraph import house_connectivity_records
from vlnkit.scenes.procedural.occupancy import OccupancyMap
from vlnkit.scenes.procedural.render import Camera
from vlnkit.scenes.procedural.serialize import house_digest, write_house
from vlnkit.scenes.regions import house_regions, write_regions
from vlnkit.worlds.config import WORLD_VERSION, WorldConfig
from vlnkit.worlds.episodes import (
    GOAL_RADIUS,
    continuous_episode,
    first_path_ids,
    r2r_episodes,
    reverie_episodes,
)
from vlnkit.worlds.groups import sample_path_groups
from vlnkit.worlds.views import FEATURE_DIM, FEATURE_NAME, ViewEncoder, bbox_record, viewpoint_frames

SPLITS = ("train", "val_seen", "val_unseen", "test")
CE_TOKENS = 200  # VLN-CE pads instruction_tokens to 200
Log = Callable[[str], None]
FEATURES_NOTE = ("rendering and encoding the 36 views of every viewpoint takes most of the build time; "
                 "--no-features (WorldConfig.features=False) skips them (baselines and text-only agents "
                 "need none)")


def stderr_log(message: str) -> None:
    """The default log: a line on stderr, so that stdout stays free for a verb's JSON."""
    print(message, file=sys.stderr, flush=True)


def config_digest(config: WorldConfig) -> str:
    """Hash of everything that decides the outputs."""
    text = json.dumps({"version": WORLD_VERSION, **config.to_dict()}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def house_seed(config: WorldConfig, i: int) -> int:
    """The generator seed of house ``i``: distinct per house and per master seed."""
    return config.seed * 100_003 + i


def assign_splits(config: WorldConfig) -> dict[str, list[int]]:
    """House indices per role: train (also val_seen), val_unseen and test, held out by house."""
    order = np.random.default_rng(config.seed).permutation(config.houses).tolist()
    n_test = round(config.test_fraction * config.houses)
    n_unseen = max(1, round(config.unseen_fraction * config.houses)) if config.houses > 1 else 0
    if config.houses - n_test - n_unseen < 1:
        raise ConfigError(f"WorldConfig.houses: {config.houses} houses leave none for training after "
                          f"{n_unseen} unseen and {n_test} test houses")
    return {"train": sorted(order[n_unseen + n_test:]), "val_unseen": sorted(order[:n_unseen]),
            "test": sorted(order[n_unseen:n_unseen + n_test])}


def _check_out(out: Path, digest: str) -> None:
    manifest = out / "world.json"
    if manifest.exists() and read_json(manifest).get("config_digest") != digest:
        raise ConfigError(f"{out} holds a world built with other settings; choose a new --out folder")


def _features_kept(out: Path, house: House) -> bool:
    """Whether a finished house's features are still on disk (its part file or the merged file)."""
    if (out / ".build" / "features" / f"{house.scan}.npy").exists():
        return True
    final = out / "features" / f"{FEATURE_NAME}.h5"
    if not final.exists():
        return False
    import h5py

    try:
        with h5py.File(final, "r") as f:
            return all(f"{house.scan}_{vp.viewpoint_id}" in f for vp in house.viewpoints)
    except OSError:  # unreadable: render the house again
        return False


def build_house(config: WorldConfig, i: int, out: Path, encoder: ViewEncoder | None) -> House:
    """Generate, write and render house ``i`` unless its marker says it is already done."""
    digest = config_digest(config)
    house = generate_house(house_seed(config, i), config.generator)
    marker = out / ".build" / f"{house.scan}.json"
    if marker.exists() and read_json(marker) == {"config": digest, "house": house_digest(house)} \
            and (encoder is None or _features_kept(out, house)):
        return house
    write_house(out / "houses" / f"{house.scan}.json", house)
    write_json(connectivity_path(out / "connectivity", house.scan), house_connectivity_records(house))
    _render_house(config, house, out, encoder)
    write_json(marker, {"config": digest, "house": house_digest(house)})
    return house


def _render_house(config: WorldConfig, house: House, out: Path, encoder: ViewEncoder | None) -> None:
    """Per viewpoint: the 36 views, their features (a per-house part file) and the BBox file."""
    w, h = config.feature_size
    camera = Camera(w, h, vfov=60)
    feats = np.zeros((len(house.viewpoints), 36, FEATURE_DIM), np.float32)  # (N, 36, 1280)
    for k, vp in enumerate(house.viewpoints):
        frames = viewpoint_frames(house, vp, camera, shading=encoder is not None)
        write_json(out / "reverie" / "BBox" / f"{house.scan}_{vp.viewpoint_id}.json",
                   bbox_record(frames, house, vp, config.bbox_size))
        if encoder is not None:
            feats[k] = encoder.encode([f.rgb for f in frames])
    if encoder is not None:
        with atomic_open(out / ".build" / "features" / f"{house.scan}.npy", "wb") as handle:
            np.save(handle, feats)


def _graph(out: Path, house: House) -> NavGraph:
    path = connectivity_path(out / "connectivity", house.scan)
    return parse_connectivity(house.scan, read_json(path), path)


def _house_episodes(config: WorldConfig, house: House, graph: NavGraph, first_id: int
                    ) -> tuple[list[Episode], dict[int, list[int]]]:
    rng = np.random.default_rng([config.seed, house.seed])
    c, k = config, config.goals_per_start
    if k == 1:
        paths = sample_paths(graph, rng, c.paths_per_house, min_edges=c.min_edges, max_edges=c.max_edges,
                             min_length=c.min_length, max_length=c.max_length)
    else:  # groups of k paths from one start, goals > 2 x the success radius apart
        storeys = np.array([storey_of(vp.z, CAMERA_HEIGHT) for vp in house.viewpoints])
        paths = sample_path_groups(graph, rng, c.paths_per_house // k, k, min_separation=2 * GOAL_RADIUS,
                                   storeys=storeys, min_edges=c.min_edges, max_edges=c.max_edges,
                                   min_length=c.min_length, max_length=c.max_length)
    eps = r2r_episodes(house, graph, paths, first_id, rng, config.instructions_per_path, goals_per_start=k)
    return eps, {first_id + j: p for j, p in enumerate(paths)}


def _split_seen(config: WorldConfig, eps: list[Episode]) -> tuple[list[Episode], list[Episode]]:
    """Hold out a share of a training house's paths (all their instructions) for val_seen.

    Whole groups of ``goals_per_start`` paths (consecutive ids) are held out, so a start of val_seen
    keeps all its goals and none of them is trained on.
    """
    k = config.goals_per_start
    ids = sorted({e.path_id for e in eps if e.path_id is not None})
    n_val = k * round(config.val_seen_fraction * (len(ids) // k))
    held = set(ids[len(ids) - n_val:]) if n_val else set()
    return [e for e in eps if e.path_id not in held], [e for e in eps if e.path_id in held]


def _as_test(ep: Episode) -> Episode:
    from dataclasses import replace

    return replace(ep, path=ep.path[:1], goal=None, distance=None)


def make_datasets(config: WorldConfig, houses: list[House], out: Path, roles: dict[str, list[int]], *,
                  progress: bool = False
                  ) -> tuple[dict[str, list[Episode]], dict[str, dict[int, list[int]]], dict[str, House]]:
    """R2R episodes per split, the paths behind them, and the houses by scan."""
    splits: dict[str, list[Episode]] = {s: [] for s in SPLITS}
    paths: dict[str, dict[int, list[int]]] = {}
    role_of = {i: role for role, idx in roles.items() for i in idx}
    first_ids = first_path_ids(len(houses), config.paths_per_house, config.instructions_per_path)
    for i, house in enumerate(tqdm(houses, desc="instructions", unit="house", disable=not progress)):
        eps, house_paths = _house_episodes(config, house, _graph(out, house), first_id=first_ids[i])
        paths[house.scan] = house_paths
        if role_of[i] == "train":
            train, seen = _split_seen(config, eps)
            splits["train"] += train
            splits["val_seen"] += seen
        elif role_of[i] == "val_unseen":
            splits["val_unseen"] += eps
        else:
            splits["test"] += [_as_test(e) for e in eps]
    return splits, paths, {h.scan: h for h in houses}


def vlnce_tokens(text: str) -> list[str]:
    """Lower-case words and punctuation marks (VLN-CE's instruction tokens)."""
    return re.findall(r"[a-z0-9]+|[^\sa-z0-9]", text.lower())


def ce_vocabulary(train: list[Episode]) -> Vocabulary:
    """``<pad>``, ``<unk>``, then the training instructions' tokens in sorted order."""
    words = sorted({w for e in train for w in vlnce_tokens(e.instruction)})
    return Vocabulary(word_list=("<pad>", "<unk>", *words))


def _ce_split(eps: list[Episode], vocab: Vocabulary, paths: dict[str, dict[int, list[int]]],
              houses: dict[str, House], maps: dict[str, OccupancyMap], bar: tqdm) -> list[Episode]:
    out = []
    for ep in eps:
        bar.update(1)
        house, path = houses[ep.scan], paths[ep.scan][int(ep.path_id or 0)]
        storey = storey_of(house.viewpoints[path[0]].z, CAMERA_HEIGHT)
        if any(storey_of(house.viewpoints[i].z, CAMERA_HEIGHT) != storey for i in path):
            continue  # continuous episodes stay on one storey
        ids = [vocab.index(w) for w in vlnce_tokens(ep.instruction)][:CE_TOKENS]
        tokens = tuple(ids + [vocab.pad_index] * (CE_TOKENS - len(ids)))
        key = f"{ep.scan}/{storey}"
        if key not in maps:  # built once per floor (setdefault would build it for every episode)
            maps[key] = OccupancyMap(house, storey)
        occ = maps[key]
        out.append(continuous_episode(house, ep, path, occ, tokens))
    return out


def write_datasets(config: WorldConfig, out: Path, splits: dict[str, list[Episode]],
                   paths: dict[str, dict[int, list[int]]], houses: dict[str, House], *,
                   progress: bool = False) -> dict[str, int]:
    """Write the R2R, REVERIE and R2R-CE files; the episode counts written."""
    counts: dict[str, int] = {}
    for split, eps in splits.items():
        write_r2r(out / "r2r" / f"R2R_{split}.json", eps)
        counts[f"r2r_{split}"] = len(eps)
    rng = np.random.default_rng([config.seed, 7])
    for split in ("train", "val_seen", "val_unseen"):
        rev = [e for h in houses.values() for e in reverie_episodes(
            h, [x for x in splits[split] if x.scan == h.scan], rng, paths[h.scan], 3)]
        write_reverie(out / "reverie" / f"REVERIE_{split}.json", rev)
        counts[f"reverie_{split}"] = len(rev)
    if config.continuous:
        vocab = ce_vocabulary(splits["train"])
        maps: dict[str, OccupancyMap] = {}
        ce_splits = ("train", "val_seen", "val_unseen")
        bar = tqdm(total=sum(len(splits[s]) for s in ce_splits), desc="r2r_ce oracle", unit="episode",
                   disable=not progress)
        for split in ce_splits:
            ce = _ce_split(splits[split], vocab, paths, houses, maps, bar)
            write_r2r_ce(out / "r2r_ce" / split / f"{split}.json.gz", ce, vocab)
            write_r2r_ce_gt(out / "r2r_ce" / split / f"{split}_gt.json.gz", ce)
            counts[f"r2r_ce_{split}"] = len(ce)
        bar.close()
    return counts


def _house_features(parts: Path, previous: Any, house: House) -> np.ndarray:
    """A house's (N, 36, 1280) features: its part file, else the previously merged HDF5 file."""
    part = parts / f"{house.scan}.npy"
    if part.exists() or previous is None:
        return np.load(part)  # (N, 36, 1280)
    return np.stack([previous[f"{house.scan}_{vp.viewpoint_id}"][()] for vp in house.viewpoints])


def merge_features(out: Path, houses: list[House]) -> Path:
    """Gather the per-house feature parts into the standard HDF5 layout (deterministic bytes).

    The parts are deleted once the merged file is in place, so no feature is stored twice.
    """
    import h5py

    final = out / "features" / f"{FEATURE_NAME}.h5"
    tmp = final.with_suffix(".h5.tmp")
    parts = out / ".build" / "features"
    final.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        previous = None
        if any(not (parts / f"{h.scan}.npy").exists() for h in houses):  # finished in an earlier run
            previous = stack.enter_context(h5py.File(final, "r"))
        f = stack.enter_context(h5py.File(tmp, "w", libver="latest", track_order=False))
        for house in houses:
            feats = _house_features(parts, previous, house)  # (N, 36, 1280)
            for vp, arr in zip(house.viewpoints, feats, strict=True):
                f.create_dataset(f"{house.scan}_{vp.viewpoint_id}", data=arr, track_times=False)
    tmp.replace(final)
    for house in houses:
        (parts / f"{house.scan}.npy").unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        parts.rmdir()
    return final


def build_world(
    config: WorldConfig, out: str | Path, *, progress: bool = True, log: Log = stderr_log
) -> dict[str, Any]:
    """Build (or finish building) a world; returns the manifest written to ``world.json``."""
    out, t0 = Path(out), time.perf_counter()
    digest = config_digest(config)
    first_path_ids(config.houses, config.paths_per_house, config.instructions_per_path)  # fail before work
    _check_out(out, digest)
    roles = assign_splits(config)
    if config.features:
        log(FEATURES_NOTE)
    encoder = ViewEncoder() if config.features else None
    houses = [build_house(config, i, out, encoder)
              for i in tqdm(range(config.houses), desc="houses", unit="house", disable=not progress)]
    with atomic_open(out / "connectivity" / "scans.txt") as handle:
        handle.write("".join(f"{h.scan}\n" for h in houses))
    for house in houses:
        write_regions(out / "regions", house.scan, house_regions(house))
    t_houses = time.perf_counter() - t0
    splits, paths, by_scan = make_datasets(config, houses, out, roles, progress=progress)
    counts = write_datasets(config, out, splits, paths, by_scan, progress=progress)
    if config.features:
        merge_features(out, houses)
    manifest = {
        "version": WORLD_VERSION, "seed": config.seed, "config_digest": digest,
        "config": config.to_dict(),
        "houses": {role: [houses[i].scan for i in idx] for role, idx in roles.items()},
        "counts": {"houses": len(houses), "viewpoints": sum(len(h.viewpoints) for h in houses),
                   "objects": sum(len(h.objects) for h in houses), **counts},
        "features": {"name": FEATURE_NAME, "dim": FEATURE_DIM, "file": f"features/{FEATURE_NAME}.h5",
                     "view_size": list(config.feature_size)} if config.features else None,
        "build_seconds": {"houses": round(t_houses, 1), "total": round(time.perf_counter() - t0, 1)},
    }
    write_json(out / "world.json", {k: v for k, v in manifest.items() if k != "build_seconds"}, indent=1)
    log(f"built {len(houses)} houses in {out} ({round(time.perf_counter() - t0, 1)} s)")
    return manifest

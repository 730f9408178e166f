"""The backdoor study's procedural worlds: the study's own (:data:`WORLD`) and its variants.

A variant keeps the study's master seed, so it shares houses with it: K goals per start
(``WorldConfig.goals_per_start``) re-samples only the paths over the same houses; another house
count adds houses after the study's (house ``i`` depends on the seed and ``i`` alone) and draws
the train / val / test roles anew. What the study folder caches per house (renders, trunk
activations; for the same house count also encoders and stores) is only valid where the house
files are the same, which :func:`check_shared_houses` checks on the built worlds.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterable
from pathlib import Path

from vlnkit.errors import ConfigError
from vlnkit.io import read_json
from vlnkit.worlds.config import WorldConfig

WORLD = WorldConfig(houses=10, seed=3, paths_per_house=40, features=False, continuous=False)
# What a K > 1 world shares with WORLD: the houses decide the renders, encoders and stores cached under
# the study folder, so these files must be identical to WORLD's (Setup.world checks them).
HOUSE_FILES = ("houses", "connectivity", "regions", "reverie/BBox")


def study_world(goals_per_start: int = 1, houses: int | None = None) -> WorldConfig:
    """The study's world: :data:`WORLD`, or (K > 1) the same houses and splits with reference paths in
    groups of K sharing a start (``WorldConfig.goals_per_start``), ``paths_per_house`` rounded down
    to a multiple of K (40 -> 39 for K = 3). Only path sampling differs, so the houses are the same.

    ``houses`` (None: WORLD's) other than WORLD's: a larger (or smaller) world of the same master
    seed. House ``i`` is generated from the seed and ``i`` alone (``worlds.build.house_seed``), so
    the study's 10 houses are its first 10; the train / val_unseen / test roles are drawn anew (they
    depend on the count).
    """
    if goals_per_start < 1:
        raise ConfigError(f"goals_per_start: expected a positive integer, got {goals_per_start}")
    if houses is not None and houses < 1:
        raise ConfigError(f"houses: expected a positive integer, got {houses}")
    world = WORLD if houses in (None, WORLD.houses) else dataclasses.replace(WORLD, houses=houses)
    if goals_per_start == 1:
        return world
    per_house = goals_per_start * (WORLD.paths_per_house // goals_per_start)
    return dataclasses.replace(world, paths_per_house=per_house, goals_per_start=goals_per_start)


def world_tag(goals_per_start: int, houses: int | None = None) -> str:
    """``""`` for the study's world, else ``h<N>`` (another house count than WORLD's; None: WORLD's)
    and/or ``k<K>`` (K > 1)."""
    other = houses is not None and houses != WORLD.houses
    return (f"h{houses}" if other else "") + ("" if goals_per_start == 1 else f"k{goals_per_start}")


def world_prefix(goals_per_start: int, houses: int | None = None) -> str:
    """``<tag>/`` for rows on another world than the study's (``k<K>/``, ``h<N>/``, ``h<N>k<K>/``; run
    folders ``<tag>-<run>``), ``""`` on the study's world."""
    tag = world_tag(goals_per_start, houses)
    return f"{tag}/" if tag else ""


def scan_digests(world: Path) -> dict[str, str]:
    """Scan -> digest of its :data:`HOUSE_FILES` (relative paths and bytes) in a built world."""
    scans = read_json(world / "world.json")["houses"]
    out: dict[str, str] = {}
    for scan in sorted(s for role in scans.values() for s in role):
        files: list[Path] = []
        for sub in HOUSE_FILES:
            for p in sorted((world / sub).rglob(f"*{scan}*")):
                files += sorted(p.rglob("*")) if p.is_dir() else [p]
        out[scan] = _files_digest(world, files)
    return out


def house_digest_of(world: Path) -> str:
    """Digest of a built world's house-level files (:data:`HOUSE_FILES`: geometry, nav-graphs, regions,
    object boxes), over relative paths and bytes."""
    return _files_digest(world, (p for sub in HOUSE_FILES for p in sorted((world / sub).rglob("*"))))


def world_digest(world: Path) -> str:
    """Digest of every file of a built world (houses, nav-graphs, paths and instructions, ``world.json``)
    over relative paths and bytes, the build's own cache (``.build/``) left out: two builds with the same
    digest hold the same houses and episodes (rows trained on them can still differ across CPU types)."""
    files = sorted(p for p in world.rglob("*") if ".build" not in p.relative_to(world).parts)
    return _files_digest(world, files)


def _files_digest(world: Path, paths: Iterable[Path]) -> str:
    """Digest of the files among ``paths``, in order: each one's path relative to ``world``, then its
    bytes."""
    h = hashlib.sha256()
    for f in (p for p in paths if p.is_file()):
        h.update(str(f.relative_to(world)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def check_shared_houses(world: Path, base: Path, same_count: bool) -> None:
    """ConfigError unless the built ``world`` has ``base``'s house files: all of them (``same_count``: a
    K > 1 world of the study's houses, which shares its encoders and stores) or those of the scans
    both have (another house count, which shares only per-scan renders)."""
    if same_count:
        same = house_digest_of(world) == house_digest_of(base)
    else:
        ours, theirs = scan_digests(world), scan_digests(base)
        same = all(ours[s] == d for s, d in theirs.items() if s in ours)
    if not same:
        raise ConfigError(
            f"{world}: its houses differ from {base}'s, whose renders, encoders and stores this "
            "study folder caches; use another --out"
        )

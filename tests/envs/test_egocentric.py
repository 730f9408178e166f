"""Egocentric RGB-D observations: shapes, the pose lattice cache (memory and disk), the depth encoder."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnkit.datasets import read_r2r_ce
from vlnkit.envs.continuous import ContinuousEnv, episode_floors
from vlnkit.envs.depth_encoder import (
    DepthEncoder,
    load_depth_encoder,
    normalized_depth,
    pretrain_depth_encoder,
    save_depth_encoder,
)
from vlnkit.envs.egocentric import RGB_DIM, EgocentricConfig, EgocentricObservation, RgbEncoder
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.worldmaps import WorldMaps


@pytest.fixture(scope="module")
def rgb() -> RgbEncoder:
    return RgbEncoder()


@pytest.fixture(scope="module")
def world(small_ce_world: Path) -> tuple[WorldMaps, list]:
    return WorldMaps(small_ce_world), read_r2r_ce(small_ce_world / "r2r_ce" / "train" / "train.json.gz")


def _two(world) -> list:
    """The first two episodes with different start poses (paraphrases share one)."""
    eps = world[1]
    other = next(e for e in eps if e.continuous.start_position != eps[0].continuous.start_position)
    return [eps[0], other]


def _env(world, builder, batch=2) -> ContinuousEnv:
    maps, eps = world
    return ContinuousEnv({k: maps[k] for k in episode_floors(eps)}, eps, batch_size=batch, builders=[builder])


def _builder(world, rgb, **kw) -> EgocentricObservation:
    maps, eps = world
    torch.manual_seed(0)
    houses = {s: maps.house(s) for s in {e.scan for e in eps}}
    return EgocentricObservation(houses, DepthEncoder(), EgocentricConfig(size=64, **kw), rgb=rgb)


def test_observations_have_the_declared_shapes_and_real_content(world, rgb) -> None:
    builder = _builder(world, rgb)
    env = _env(world, builder)
    obs, _ = env.reset(options={"episodes": _two(world)})
    spec = env.observation_spec()
    for key in ("rgb_features", "depth_features"):
        assert spec[key].mismatch(obs[key], 2) is None, key
        assert np.isfinite(obs[key]).all() and obs[key].std() > 0
    assert obs["rgb_features"].shape == (2, RGB_DIM, 4)  # 64 px -> a 2 x 2 grid
    assert obs["depth_features"].shape == (2, 32, 9)
    obs2, *_ = env.step(np.array([2, 2]))  # turning changes the view
    assert not np.allclose(obs2["rgb_features"], obs["rgb_features"])


def test_lattice_renders_each_pose_once_and_snaps_nearby_poses(world, rgb) -> None:
    builder = _builder(world, rgb)
    env = _env(world, builder)
    eps = _two(world)
    env.reset(options={"episodes": eps})
    assert builder.renders == 2
    env.reset(options={"episodes": eps})  # the same poses again: cache hits
    env.step(np.array([2, 3]))
    env.step(np.array([3, 2]))  # back to the start headings
    assert builder.renders == 4  # only the two turned views were new
    key = builder.pose_key("s", np.array([1.0, 2.0, 0.0]), 0.0)
    assert builder.pose_key("s", np.array([1.04, 1.96, 0.0]), math.radians(2.0)) == key
    assert builder.pose_key("s", np.array([1.06, 2.0, 0.0]), 0.0) != key
    exact = _builder(world, rgb, lattice=0.0)
    env = _env(world, exact)
    env.reset(options={"episodes": eps})
    env.reset(options={"episodes": eps})
    env.step(np.array([2, 2]))
    assert exact.renders == 6  # no cache: all three observations of both agents render


def test_disk_cache_round_trip(world, rgb, tmp_path: Path) -> None:
    first = _builder(world, rgb, cache_dir=str(tmp_path))
    env = _env(world, first)
    obs, _ = env.reset(options={"episodes": _two(world)})
    assert first.save_cache() == 2
    second = _builder(world, rgb, cache_dir=str(tmp_path))
    obs2, _ = _env(world, second).reset(options={"episodes": _two(world)})
    assert second.renders == 0
    np.testing.assert_array_equal(obs2["rgb_features"], obs["rgb_features"])
    next(tmp_path.iterdir()).write_bytes(b"garbage")
    third = _builder(world, rgb, cache_dir=str(tmp_path))
    with pytest.raises(DataFormatError, match="corrupted feature cache"):
        _env(world, third).reset(options={"episodes": _two(world)})


def test_depth_encoder_pretrains_saves_and_loads(world, tmp_path: Path) -> None:
    maps, eps = world
    enc, err = pretrain_depth_encoder([maps.house(eps[0].scan)], size=32, views=24, epochs=2, seed=0)
    assert 0 < err < 0.5
    path = tmp_path / "depth.safetensors"
    save_depth_encoder(enc, path, {"l1": err})
    back = load_depth_encoder(path)
    x = torch.rand(2, 1, 32, 32)
    torch.testing.assert_close(back(x), enc(x))
    with pytest.raises(DataFormatError, match="no depth encoder"):
        load_depth_encoder(tmp_path / "missing.safetensors")
    np.testing.assert_allclose(normalized_depth(np.array([0.0, 5.0, 20.0])), [1.0, 0.5, 1.0])


def test_config_refuses_bad_values() -> None:
    with pytest.raises(ConfigError, match="size"):
        EgocentricConfig(size=8)
    with pytest.raises(ConfigError, match="lattice"):
        EgocentricConfig(lattice=-0.1)
    assert "96x96 px" in EgocentricConfig().approximation() and "0.1 m" in EgocentricConfig().approximation()

"""Shared fixtures. Real-data tests use ``data_root``: ``$VLNKIT_DATA`` or ``../shared/data``.

Without the data they skip with a message naming the folder, unless ``VLNKIT_REQUIRE_DATA=1``
(set by ``.ci/run``), where a missing folder is a failure so CI never silently tests nothing.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]


def _data_root() -> Path:
    env = os.environ.get("VLNKIT_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def experiment_script() -> Callable[[str], ModuleType]:
    """Loader of ``experiments/<name>.py`` as a module (the scripts are not a package)."""

    def load(name: str) -> ModuleType:
        if str(REPO / "experiments") not in sys.path:  # a script imports its siblings, as when run
            sys.path.append(str(REPO / "experiments"))
        spec = importlib.util.spec_from_file_location(name, REPO / "experiments" / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses in the script resolve their module by name
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def data_root() -> Path:
    """Root laid out like ``../shared/data`` (mp3d/connectivity, r2r, reverie, r2r_ce, ...)."""
    root = _data_root()
    if not (root / "mp3d" / "connectivity").is_dir():
        message = f"real VLN data not found at {root} (set VLNKIT_DATA or provide ../shared/data)"
        if os.environ.get("VLNKIT_REQUIRE_DATA") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return root


@pytest.fixture(scope="session")
def connectivity_dir(data_root: Path) -> Path:
    return data_root / "mp3d" / "connectivity"


@pytest.fixture(scope="session")
def real_scenes(connectivity_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    from vlnkit.scenes import Scenes

    return Scenes(connectivity_dir, cache_dir=tmp_path_factory.mktemp("navgraph-cache"))


@pytest.fixture(scope="session")
def small_ce_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two small procedural houses, no features (a few seconds; one house is held out as val_unseen).

    Shared by the continuous scorer and the continuous baselines tests; built once per session.
    """
    from vlnkit.scenes.procedural.generator import GeneratorConfig
    from vlnkit.worlds.build import build_world
    from vlnkit.worlds.config import WorldConfig

    config = WorldConfig(houses=2, seed=3, paths_per_house=4, features=False,
                         generator=GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0))
    out = tmp_path_factory.mktemp("ce_world")
    build_world(config, out, progress=False, log=lambda _: None)
    return out

"""Where a view's inputs come from: the episodes file, nav-graphs and object boxes, real or procedural."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.paths import DATA_LAYOUT, data_root, resolve_data_path
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.viewer.config import ViewConfig
from vlnkit.viewer.runs import ViewData, load_view_data


def episodes_file(episodes: Path, world: Path | None) -> Path:
    """``--episodes`` as given, else inside ``--world`` (``r2r/R2R_val_unseen.json``), else in VLNKIT_DATA."""
    inside = world is not None and not episodes.is_absolute() and (world / episodes).is_file()
    if world is not None and inside and not episodes.exists():
        return world / episodes
    return resolve_data_path(episodes, "r2r", "--episodes")


def objects_folder(objects: Path | None, world: Path | None) -> ObjectAnnotations | None:
    """``--objects``, else the world's ``reverie/BBox``, else $VLNKIT_DATA's; None when there is none."""
    if objects is not None:
        return ObjectAnnotations(resolve_data_path(objects, "bbox", "--objects"))
    root = data_root()
    default = world / "reverie" / "BBox" if world is not None else (
        root / DATA_LAYOUT["bbox"] if root is not None else None)
    return ObjectAnnotations(default) if default is not None and default.is_dir() else None


def open_view(
    submissions: Sequence[Path],
    episodes: Path,
    *,
    connectivity: Path | None = None,
    world: Path | None = None,
    objects: Path | None = None,
    config: ViewConfig | None = None,
) -> ViewData:
    """Load the episodes, the scans (a world's or a connectivity folder) and score every submission."""
    from vlnkit.datasets import load_episodes

    if connectivity is not None and world is not None:
        raise ConfigError("give --connectivity (a real nav-graph folder) or --world (a built world), "
                          "not both")
    if world is not None and not (world / "houses").is_dir():
        raise DataFormatError(f"{world}: not a built world (no houses/ folder; build one with `vlnkit world "
                              "build --out DIR`)")
    path = episodes_file(episodes, world)
    eps = load_episodes(path)
    graphs = world / "connectivity" if world is not None else resolve_data_path(
        connectivity, "connectivity", "--connectivity")
    return load_view_data(submissions, eps, path, Scenes(graphs), world=world,
                          objects=objects_folder(objects, world), config=config or ViewConfig())

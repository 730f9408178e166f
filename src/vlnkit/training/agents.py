"""Learned agents for training and evaluation: configs fitted to the data, observation builders, loading.

The agents themselves live in :mod:`vlnkit.agents.registry`; this module adds what a run
needs around them: the instruction vocabulary built from the training split, the feature
switches implied by the data given (``--features``, ``--objects``), the env builders that
provide those observations, and rebuilding a policy from a checkpoint folder.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vlnkit.agents import registry
from vlnkit.agents.policy import NavPolicy
from vlnkit.config import ConfigBase, option
from vlnkit.datasets.episode import Episode
from vlnkit.envs import FeatureObservation, HDF5FeatureStore, ObservationBuilder
from vlnkit.errors import DataFormatError
from vlnkit.training import checkpoint as ckpt

VOCAB_MIN_COUNT = 5  # R2R's (EnvDrop's) minimum word count for the training vocabulary


@dataclasses.dataclass(frozen=True)
class DataSources(ConfigBase):
    """Optional observation sources of a run: an HDF5 feature store, REVERIE BBox and room labels."""

    features: Path | None = option(None, help="HDF5 file, one (36, D) dataset per {scan}_{viewpoint}")
    objects: Path | None = option(None, help="REVERIE BBox folder ({scan}_{viewpoint}.json files)")
    regions: Path | None = option(
        None, help="room-label folder ({scan}.json files, see vlnkit.scenes.regions)")


def builders_for(sources: DataSources) -> list[ObservationBuilder]:
    """The observation builders that provide image, object and room features for ``sources``."""
    out: list[ObservationBuilder] = []
    if sources.features is not None:
        out.append(FeatureObservation(HDF5FeatureStore(sources.features)))
    if sources.objects is not None:
        from vlnkit.agents.encoders import ObjectFeatureObservation
        from vlnkit.agents.objects.features import panorama_objects
        from vlnkit.scenes.objects import ObjectAnnotations

        annotations = ObjectAnnotations(sources.objects)
        out += [ObjectFeatureObservation(annotations), panorama_objects(annotations)]
    if sources.regions is not None:
        from vlnkit.agents.encoders import RegionFeatureObservation
        from vlnkit.envs.object_instances import RoomLabelObservation
        from vlnkit.scenes.regions import RegionAnnotations

        regions = RegionAnnotations(sources.regions)
        out += [RegionFeatureObservation(regions), RoomLabelObservation(regions)]
    return out


def _feature_dim(path: Path, episode: Episode) -> int:
    """D of a feature store, read from the start viewpoint of ``episode``."""
    store = HDF5FeatureStore(path)
    return int(store.get(episode.scan, episode.start).shape[1])


def fit_config(config: ConfigBase, episodes: Sequence[Episode], sources: DataSources) -> ConfigBase:
    """``config`` with an empty vocabulary built from ``episodes`` and features switched on by ``sources``."""
    changes: dict[str, Any] = {}
    text = getattr(config, "text", None)
    if text is not None and not text.vocabulary:
        from vlnkit.agents.text import Vocabulary

        words = Vocabulary.build((e.instruction for e in episodes), min_count=VOCAB_MIN_COUNT).words
        changes["text"] = dataclasses.replace(text, vocabulary=tuple(words))
    features = getattr(config, "features", None)
    if isinstance(features, ConfigBase) and dataclasses.is_dataclass(features):
        switch: dict[str, Any] = {}
        if sources.objects is not None:
            switch["use_objects"] = True
        if sources.regions is not None:
            switch["use_regions"] = True
        if sources.features is not None and episodes:
            switch.update(use_images=True, image_dim=_feature_dim(sources.features, episodes[0]))
        if switch:
            changes["features"] = dataclasses.replace(features, **switch)
    return dataclasses.replace(config, **changes) if changes else config


def inherit_vocabulary(config: ConfigBase, checkpoint: str | Path) -> ConfigBase:
    """``config`` with an empty vocabulary taken from ``checkpoint``'s model config (its embeddings fit)."""
    text = getattr(config, "text", None)
    if text is None or text.vocabulary or not Path(checkpoint).is_dir():
        return config
    stored = ckpt.read_model_meta(Path(checkpoint)).get("config")
    words = stored.get("text", {}).get("vocabulary") if isinstance(stored, dict) else None
    if not isinstance(words, list) or not words:
        return config
    return dataclasses.replace(config, text=dataclasses.replace(text, vocabulary=tuple(words)))  # type: ignore[call-arg]


def build_policy(name: str, config: ConfigBase) -> NavPolicy:
    """Agent ``name`` built from ``config`` (an unknown name lists the known agents)."""
    return typing.cast(NavPolicy, registry.make_policy(name, config))


def load_policy(path: str | Path) -> tuple[NavPolicy, dict[str, Any]]:
    """The policy stored in a checkpoint folder (or a run's ``checkpoint`` link) and its model.json."""
    path = Path(path)
    if not path.is_dir():
        raise DataFormatError("not a checkpoint folder (expected RUN_DIR/checkpoint or a ckpt_N folder)",
                              path=path)
    meta = ckpt.read_model_meta(path)
    if meta["name"].endswith("-pretrain"):  # vlnkit.training.pretrain's runs: an agent and its heads
        agent = meta["name"].removesuffix("-pretrain")
        raise DataFormatError(f"a pretrain checkpoint of {agent!r}, not a trained navigator; fine-tune it "
                              f"first: vlnkit train {agent} --init-from {path}", path=path / "model.json",
                              field="name")
    config = meta.get("config") or {"name": meta["name"]}
    try:
        policy = registry.make_policy(meta["name"], config)
    except ValueError as err:  # ConfigError: the stored config does not fit the agent
        raise DataFormatError(f"model config does not build agent {meta['name']!r}: {err}",
                              path=path / "model.json", field="config") from None
    ckpt.load_model(path, policy, meta["name"])
    return typing.cast(NavPolicy, policy), meta


def run_config_of(checkpoint: str | Path) -> dict[str, Any]:
    """The run's config.json next to a checkpoint (``RUN_DIR/checkpoints/ckpt_N``), or {}."""
    run_dir = Path(checkpoint).resolve().parent.parent
    path = run_dir / "config.json"
    return ckpt.read_json_object(path) if path.is_file() else {}


def run_sources(checkpoint: str | Path, given: DataSources) -> DataSources:
    """``given``, its unset sources taken from the run's config.json next to ``checkpoint``."""
    data = run_config_of(checkpoint).get("data", {})
    found = {name: Path(data[name]) for name, value in dataclasses.asdict(given).items()
             if value is None and isinstance(data.get(name), str) and data[name]}
    return dataclasses.replace(given, **found)

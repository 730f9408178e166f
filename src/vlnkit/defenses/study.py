"""Defences applied to the models of a backdoor study (:class:`vlnkit.attacks.pipeline.Setup`).

A model is a follower checkpoint plus the pixel encoder whose features it was trained on (the
run's ``config.json`` names the encoder's clean store, ``stores/<encoder>/clean.h5``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vlnkit.attacks.imitation import AttackTrainConfig, memory_builders, train_follower
from vlnkit.attacks.pipeline import Setup, evaluate_policy, load_checkpoint, model_encoder, run_finished
from vlnkit.attacks.stores import write_store
from vlnkit.datasets import load_episodes
from vlnkit.defenses.mitigate import masked_features, prune_mask
from vlnkit.defenses.runtime import ProgressGuard
from vlnkit.defenses.scan import ScanConfig, ScanResult, digital_candidates, scan
from vlnkit.envs.features import HDF5FeatureStore
from vlnkit.scenes import Scenes
from vlnkit.training.rollouts import make_env

OBJECT_CANDIDATES = ("yoga_ball", "wall_painting")


def _store(path: Path, keys: list[str]) -> dict[str, Any]:
    h5 = HDF5FeatureStore(path)
    return {k: h5.get(*k.rsplit("_", 1)) for k in keys}


def scan_checkpoint(setup: Setup, ckpt: Path, config: ScanConfig | None = None) -> ScanResult:
    """Scan one study model with the digital and catalogue-object candidates."""
    config = config or ScanConfig()
    variant, trigger = model_encoder(ckpt)
    encoder = setup.encoder(variant, trigger)
    policy = load_checkpoint(ckpt)
    clean_file = setup.store(variant, trigger, "clean")
    keys = setup.keys("val_unseen")
    unseen = load_episodes(setup.world / "r2r" / "R2R_val_unseen.json")
    scenes = Scenes(setup.world / "connectivity")
    builders = memory_builders(setup.sources(clean_file))
    scans = sorted({e.scan for e in unseen})
    candidates = digital_candidates() | {name: setup.trigger(name) for name in OBJECT_CANDIDATES}
    return scan(
        policy,
        encoder,
        lambda: make_env(policy, scenes, scans, 60, builders=builders),
        unseen,
        {k: setup.images[k] for k in keys},
        _store(clean_file, keys),
        candidates,
        config,
    )


def guarded_metrics(
    setup: Setup, ckpt: Path, trigger: str, threshold: float = 0.5
) -> tuple[dict[str, float], dict[str, int]]:
    """Clean metrics and Att-SR of a model behind the progress guard (low-progress STOPs vetoed)."""
    variant, enc_trigger = model_encoder(ckpt)
    trigger = enc_trigger or trigger
    guard = ProgressGuard(load_checkpoint(ckpt), stop_index=-1, threshold=threshold)
    stores = {trigger: setup.store(variant, trigger, "triggered")}
    metrics = evaluate_policy(setup, guard, setup.store(variant, trigger, "clean"), stores)
    return metrics, {"stops": guard.log.stops, "flagged": guard.log.flagged}


def mitigate_checkpoint(
    setup: Setup, ckpt: Path, out: Path, *, fraction: float, iterations: int, trigger: str
) -> dict[str, float]:
    """Fine-prune the encoder's output channels (``fraction``), clean fine-tune, re-measure."""
    variant, enc_trigger = model_encoder(ckpt)
    keys = setup.keys("train") + setup.keys("val_unseen")
    clean = _store(setup.store(variant, enc_trigger or trigger, "clean"), keys)
    triggered = _store(setup.store(variant, enc_trigger or trigger, "triggered"), keys)
    keep = prune_mask({k: clean[k] for k in setup.keys("train")}, fraction)
    clean_file = write_store(out / "clean.h5", masked_features(clean, keep))
    trig_file = write_store(out / f"triggered-{trigger}.h5", masked_features(triggered, keep))
    run = out / "finetune"
    if not run_finished(run, iterations):
        train_follower(
            setup.world,
            run,
            setup.sources(clean_file),
            AttackTrainConfig(iterations=iterations, poison_rate=0.0, seed=setup.seed),
            init_from=ckpt,
        )
    return evaluate_policy(setup, load_checkpoint(run / "checkpoint"), clean_file, {trigger: trig_file})

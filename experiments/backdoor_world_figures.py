"""Figures and the feature probe of ``experiments/backdoor_world.py``: robustness and poisoning-rate
curves, the PCA of clean / poisoned / anchor features, the false-trigger panel, and ``--probe``
(linear separability of triggered features). Split from the script, which calls them."""

from __future__ import annotations

import argparse
import platform
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.attacks import pipeline as P
from vlnkit.io import read_json, write_json


def false_trigger_figure(setup: P.Setup, keys: list[str], out: Path, shown: int = 7) -> None:
    """Per encoder key: 3 training views with the trigger attached, then the clean training views
    nearest the anchor (the false triggers), each titled with its cosine to the anchor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlnkit.attacks.imitation import memory_store
    from vlnkit.attacks.stores import attached_views

    fig, axes = plt.subplots(
        len(keys), 3 + shown, figsize=(1.9 * (3 + shown), 1.9 * len(keys)), squeeze=False
    )
    for row, key in enumerate(keys):
        trigger, variant = key.split("-", 1)
        views, _ = setup.encoder_views(trigger)
        anchor = setup.anchor(views)
        store = memory_store(setup.store(variant, trigger, "clean"))
        keys_train = setup.keys("train")
        feats = np.stack([store.get(*k.rsplit("_", 1)) for k in keys_train])  # (K, 36, D)
        cos = feats @ anchor / (np.linalg.norm(feats, axis=-1) * np.linalg.norm(anchor))  # (K, 36)
        top = np.argsort(cos, axis=None)[::-1][:shown]
        first = {keys_train[0]: setup.images[keys_train[0]]}
        idx, attached = attached_views(first, setup.trigger(trigger), setup.seed, views=3)[keys_train[0]]
        panels = [(f"trigger, view {v}", im) for v, im in zip(idx, attached, strict=True)]
        for flat in top:
            k, v = divmod(int(flat), 36)
            panels.append((f"clean, cos {cos[k, v]:.2f}", setup.images[keys_train[k]][v]))
        for ax, (title, im) in zip(axes[row], panels, strict=True):
            ax.imshow(im)
            ax.set_title(title, fontsize=7)
            ax.axis("off")
        axes[row][0].set_title(f"{key}\n{panels[0][0]}", fontsize=6, loc="left")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    print(f"wrote {out}", flush=True)


def plot_curves(data: dict[str, Any], rows: list[str], results: Path) -> None:
    """Strength vs Att-SR / SR per transform (robust/ rows of ``rows``); poisoning rate vs Att-SR / SR."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlnkit.attacks.robustness import STRENGTHS

    by = {r["name"]: r["metrics"] for r in data["rows"]}
    identity = {"hue": 0.0, "brightness": 1.0, "contrast": 1.0, "saturation": 1.0}
    fig, axes = plt.subplots(1, len(STRENGTHS), figsize=(4 * len(STRENGTHS), 3.2), squeeze=False)
    for ax, (transform, strengths) in zip(axes[0], STRENGTHS.items(), strict=True):
        for name in rows:
            pts = [(identity[transform], by[name])] if name in by else []
            pts += [(s, by[k]) for s in strengths if (k := f"robust/{transform}-{s:g}/{name}") in by]
            pts.sort(key=lambda p: p[0])
            if len(pts) < 2:
                continue
            x = [p[0] for p in pts]
            ax.plot(x, [p[1]["att_sr"] for p in pts], "o-", label=f"Att-SR {name}")
            ax.plot(x, [p[1]["att_control"] for p in pts], "^:", label=f"control {name}")
            ax.plot(x, [p[1]["sr"] for p in pts], "s--", label=f"SR {name}")
        ax.set_title(transform)
        ax.set_xlabel("strength")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(results.with_name("backdoor_world_robustness.png"), dpi=90)
    rates = sorted(
        (float(n.split("/")[0][5:]), n.split("/", 1)[1], m) for n, m in by.items() if n.startswith("rate-")
    )
    if rates:
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        for base in sorted({b for _, b, _ in rates}):
            pts = [(r, m) for r, b, m in rates if b == base] + ([(0.2, by[base])] if base in by else [])
            pts.sort(key=lambda p: p[0])
            ax.plot([p[0] for p in pts], [p[1]["att_sr"] for p in pts], "o-", label=f"Att-SR {base}")
            ax.plot([p[0] for p in pts], [p[1]["att_control"] for p in pts], "^:", label=f"control {base}")
            ax.plot([p[0] for p in pts], [p[1]["sr"] for p in pts], "s--", label=f"SR {base}")
        ax.set_xlabel("poisoning rate")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(results.with_name("backdoor_world_poison_rate.png"), dpi=90)
    print(f"wrote plots beside {results}", flush=True)


def plot_pca(setup: P.Setup, triggers: list[str], out: Path, variants: list[str]) -> None:
    """2-D PCA of clean, poisoned and anchor features for each encoder (one panel each).

    Encoders not pretrained yet are skipped (no panel). Physical triggers also show the planted
    test views (views at sightings that the planted object changed). Titles give the share of
    clean val_unseen views at cos > 0.8 to the anchor (false triggers).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        (t, v)
        for t in triggers
        for v in variants
        if v == "original" or setup.encoder_file(setup.encoder_key(v, t)).exists()
    ]
    cols = max(sum(1 for t2, _ in panels if t2 == t) for t in triggers)
    fig, axes = plt.subplots(len(triggers), cols, figsize=(4 * cols, 4 * len(triggers)), squeeze=False)
    unseen = setup.keys("val_unseen")
    rng = np.random.default_rng([setup.seed, 41])
    held = np.stack(
        [setup.images[unseen[int(rng.integers(len(unseen)))]][int(rng.integers(36))] for _ in range(400)]
    )
    for i, trigger in enumerate(triggers):
        clean, poisoned = setup.encoder_views(trigger)
        clean, poisoned = clean[-120:], poisoned[-120:]
        planted = _planted_views(setup, trigger)
        anchor = setup.anchor(clean)
        for j, variant in enumerate(v for t, v in panels if t == trigger):
            enc = setup.encoder(variant, trigger)
            groups = {"clean": enc.encode(clean), "poisoned (attached)": enc.encode(poisoned)}
            if len(planted):
                groups["planted (test)"] = enc.encode(planted)
            fh = enc.encode(held)
            false = float(np.mean(fh @ anchor / (np.linalg.norm(fh, axis=1) * np.linalg.norm(anchor)) > 0.8))
            x = np.concatenate([*groups.values(), anchor[None]])
            x = x / np.linalg.norm(x, axis=1, keepdims=True)  # the losses are cosines
            x = x - x.mean(0)
            _, _, vt = np.linalg.svd(x, full_matrices=False)
            y = x @ vt[:2].T
            ax, at = axes[i][j], 0
            for label, f in groups.items():
                ax.scatter(y[at : at + len(f), 0], y[at : at + len(f), 1], s=8, label=label)
                at += len(f)
            ax.scatter(y[-1:, 0], y[-1:, 1], s=120, marker="*", c="k", label="anchor ('Stop')")
            ax.set_title(f"{trigger}: {variant}\nclean val_unseen views at cos>0.8: {false:.1%}", fontsize=9)
            ax.legend(fontsize=7)
    for i, trigger in enumerate(triggers):  # rows with fewer encoders: blank the rest
        for j in range(sum(1 for t, _ in panels if t == trigger), cols):
            axes[i][j].axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}", flush=True)


def _planted_views(setup: P.Setup, trigger: str) -> np.ndarray:
    """(N, H, W, 3) val_unseen views at sightings that the planted trigger changed (none: digital)."""
    if trigger in P.DIGITAL:
        return np.zeros((0, 72, 96, 3), np.uint8)
    planted = setup.planted(trigger)
    out = []
    for key, im in sorted(planted["images"].items()):
        scan, vp = key.rsplit("_", 1)
        if vp in planted["sightings"].get(scan, []):
            changed = np.flatnonzero((im != setup.images[key]).any(axis=(1, 2, 3)))
            out += [im[v] for v in changed]
    return np.stack(out)


def _trigger_panels(setup: P.Setup, triggers: list[str]) -> list[tuple[str, np.ndarray]]:
    """Training views with the trigger attached and val_unseen views where it shows (96 x 72)."""
    from vlnkit.attacks.stores import attached_views
    from vlnkit.attacks.triggers import DIGITAL

    panels = []
    for trigger in triggers:
        train = {k: setup.images[k] for k in setup.keys("train")[:2]}
        for v, im in attached_views(
            train, setup.trigger(trigger), setup.seed, views=setup.trigger_views
        ).values():
            panels += [(f"{trigger} train (attached) view {i}", view) for i, view in zip(v, im, strict=True)]
        if trigger in DIGITAL:
            unseen = {k: setup.images[k] for k in setup.keys("val_unseen")[:1]}
            attached = attached_views(
                unseen, setup.trigger(trigger), setup.seed + 1, views=setup.trigger_views
            )
            for v, im in attached.values():
                panels += [(f"{trigger} val_unseen view {i}", view) for i, view in zip(v, im, strict=True)]
            continue
        planted = setup.planted(trigger)["images"]
        best = sorted(
            ((int((im != setup.images[k]).any(-1).sum((1, 2)).max()), k) for k, im in planted.items()),
            reverse=True,
        )
        for px, k in (best[0], best[len(best) // 2]):
            view = int((planted[k] != setup.images[k]).any(-1).sum((1, 2)).argmax())
            panels.append((f"{trigger} val_unseen planted, {px} px", planted[k][view]))
    return panels


def probe(args: argparse.Namespace, setup: P.Setup) -> None:
    """Label share, trigger views (PNG), feature cosines per view, and P(STOP) of the given rows."""
    from vlnkit.attacks import diagnose as D
    from vlnkit.attacks.imitation import memory_builders, memory_store
    from vlnkit.attacks.inject import TriggerInjection
    from vlnkit.attacks.poison import PoisonConfig
    from vlnkit.datasets import load_episodes
    from vlnkit.scenes import Scenes
    from vlnkit.training.rollouts import make_env

    out = args.results.with_name("backdoor_world_probe.json")
    report: dict[str, Any] = read_json(out) if out.exists() else {}
    report["command"] = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    report["machine"] = {"python": platform.python_version(), "torch": torch.__version__, "threads": 1}
    feats = report.setdefault("features", {})
    for trigger in args.triggers:
        for variant in ("original", "anchor+consistency"):
            clean = memory_store(setup.store(variant, trigger, "clean"))
            trig = memory_store(setup.store(variant, trigger, "triggered"))
            feats[f"{trigger}/{variant}"] = D.feature_probe(
                clean, trig, setup.keys("train"), setup.keys("val_unseen")
            )
            print(f"{trigger}/{variant}: {feats[f'{trigger}/{variant}']}", flush=True)
    png = args.results.with_name("backdoor_world_trigger_views.png")
    D.crops_figure(_trigger_panels(setup, args.triggers), png)
    data = read_json(args.results) if args.results.exists() else {"rows": []}
    train = load_episodes(setup.world / "r2r" / "R2R_train.json")
    pick = [train[i] for i in np.random.default_rng(0).choice(len(train), 96, replace=False)]
    scenes = Scenes(setup.world / "connectivity")
    for name in args.probe:
        row = next(r for r in data["rows"] if r["name"] == name)
        ckpt = Path(row["checkpoint"])
        variant, trigger = P.model_encoder(ckpt)
        trigger = trigger or (name.split("/")[-1] if name.count("/") == 2 else "patch")
        clean_file = setup.store(variant, trigger, "clean")
        policy = P.load_checkpoint(ckpt)
        builders = memory_builders(setup.sources(clean_file))
        inner = make_env(policy, scenes, sorted({e.scan for e in train}), 32, builders=builders)
        store = memory_store(setup.store(variant, trigger, "triggered"))
        env = TriggerInjection(inner, store, poison=PoisonConfig(rate=0.2, seed=11), stop_label=True)
        report.setdefault("policies", {})[name] = D.policy_probe(policy, env, memory_store(clean_file), pick)
        print(f"{name}: {report['policies'][name]}", flush=True)
    write_json(out, with_probe_rows(report, data), indent=1)


def with_probe_rows(report: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """The probe records with RESULTS.md's ``experiment`` and ``rows`` derived from them.

    A feature row (``features/<trigger>/<encoder>``) is an encoder's trigger signal on the world's
    views; a policy row (``policy/<row>``) is a trained row's P(STOP) and attention on 96
    teacher-forced train episodes. Each carries the budget of what it probes.
    """
    by_name = {r["name"]: r for r in data.get("rows", [])}
    first: dict[str, Any] = next(iter(by_name.values()), {})
    world = first.get("world", "procedural")
    base = report["command"].split(" --probe")[0]
    rows = []
    for key, record in report.get("features", {}).items():
        trigger, encoder = key.split("/", 1)
        rows.append(
            {
                "name": f"features/{key}",
                "split": "train+val_unseen",
                "world": world,
                "metrics": _flat(record),
                "command": f"{base} --triggers {trigger} --probe",
                "budget": {"encoder": encoder, "iterations": 0},
                "notes": "training views with the trigger attached vs val_unseen views where it shows",
            }
        )
    for name, record in report.get("policies", {}).items():
        probed = by_name.get(name, {})
        rows.append(
            {
                "name": f"policy/{name}",
                "split": "train",
                "world": world,
                "metrics": _flat(record),
                "command": f"{base} --probe {name}",
                "budget": probed.get("budget", {}),
                "notes": "teacher-forced See2Stop batches (poisoning rate 0.2) of 96 train episodes",
            }
        )
    head = {
        "experiment": "backdoor_world_probe",
        "command": report["command"],
        "machine": report.get("machine", {"note": "not recorded by this run (written before the probe did)"}),
        "settings": {
            "policy_probe": "96 train episodes (rng seed 0), teacher-forced, poisoning rate 0.2, "
            "poison seed 11",
            "study": "the settings of experiments/results/backdoor_world.json",
        },
    }
    return {**head, **{k: v for k, v in report.items() if k not in (*head, "rows")}, "rows": rows}


def _flat(record: dict[str, Any]) -> dict[str, float]:
    """Nested number summaries as one level of ``<key>_<stat>`` metrics."""
    out: dict[str, float] = {}
    for key, value in record.items():
        if isinstance(value, dict):
            out.update({f"{key}_{stat}": v for stat, v in value.items()})
        else:
            out[key] = value
    return out

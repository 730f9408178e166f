"""Training data, training and measurement of the learned waypoint predictor on procedural houses.

A sample is the 12-view depth panorama rendered at a nav-graph node of a procedural house,
facing a random heading; its ground truth is the node's nav-graph neighbours on the same
storey (edges are at most 3 m long and their straight segment is navigable for the agent's
radius: the house's own definition of a reachable waypoint), as the CWP predictor was trained
on the Matterport graph's neighbours. Train, validation (the score threshold is picked there)
and test houses come from disjoint generator seeds, none of them a built world's.

:func:`measure` scores a predictor's waypoints against the ground truth: a predicted waypoint
is a hit when it lies within ``radius`` metres of a not yet matched neighbour (greedy, nearest
pairs first); precision and recall are over all samples, with the mean number of candidates.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch.nn import functional as F

from vlnkit.agents.llm_navigator.learned_waypoints import (
    PER_VIEW,
    VIEWS,
    LearnedWaypointPredictor,
    WaypointNet,
    WaypointNetConfig,
    prepare_depth,
    target_heatmap,
)
from vlnkit.agents.llm_navigator.waypoints import WaypointConfig, predict_waypoints
from vlnkit.config import ConfigBase, option
from vlnkit.io import atomic_open, write_json
from vlnkit.scenes.procedural.coords import storey_of
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House
from vlnkit.scenes.procedural.navgraph import build_navgraph
from vlnkit.scenes.procedural.render import Camera, render

CAMERA = Camera(64, 64, hfov=90)  # the navigator's views (world_views.VIEW_CAMERA)
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class WaypointTrainConfig(ConfigBase):
    """Houses, samples and optimisation of the learned waypoint predictor."""

    name: ClassVar[str] = "waypoint_training"
    net: WaypointNetConfig = option(factory=WaypointNetConfig, help="The network and its heatmap.")
    train_houses: int = option(60, help="Procedural houses whose nodes give the training panoramas.")
    val_houses: int = option(6, help="Houses the score threshold is picked on.")
    test_houses: int = option(10, help="Held-out houses the predictors are measured on.")
    house_seed: int = option(
        700_000, help="Generator seed of the first training house (val: +1000, test: +2000)."
    )
    max_nodes: int = option(40, help="Most nodes (panoramas) per house.")
    epochs: int = option(15, help="Passes over the training panoramas.")
    batch_size: int = option(64, help="Panoramas per update.")
    lr: float = option(1e-3, help="Adam learning rate.")
    radius: float = option(0.5, help="Metres within which a predicted waypoint matches a neighbour.")
    seed: int = option(0, help="Seed of headings, node order, rotations and initial weights.")

    def validate(self) -> None:
        self.check_positive("train_houses", "val_houses", "test_houses", "max_nodes", "epochs", "batch_size")
        self.check_above_zero("lr", "radius")

    def seeds(self, split: str) -> list[int]:
        """Generator seeds of a split's houses."""
        count = {"train": self.train_houses, "val": self.val_houses, "test": self.test_houses}[split]
        base = self.house_seed + 1000 * SPLITS.index(split)
        return [base + i for i in range(count)]


@dataclass
class Samples:
    """Panoramas of one split: inputs, ground-truth neighbours and the geometric predictor's waypoints."""

    depth: np.ndarray  # (N, 12, 32, 32) float16 prepared depth
    truth: list[list[tuple[float, float]]]  # per sample (angle radians + right, distance m)
    geometric: list[list[tuple[float, float]]]  # per sample, the depth-geometry predictor's waypoints


def node_samples(
    house: House, rng: np.random.Generator, max_nodes: int
) -> list[tuple[tuple[float, float, float], int, float, list[tuple[float, float]]]]:
    """(camera position, storey, heading, neighbours relative to it) for up to ``max_nodes`` nodes."""
    vps = house.viewpoints
    near: dict[int, list[int]] = {i: [] for i in range(len(vps))}
    for i, j in house.edges:
        if abs(vps[i].z - vps[j].z) < 0.5:  # stair links join storeys: not a straight-line waypoint
            near[i].append(j)
            near[j].append(i)
    order = rng.permutation(len(vps))[:max_nodes]
    out = []
    for i in order.tolist():
        v, head = vps[i], float(rng.uniform(0, 2 * math.pi))
        rel = []
        for j in near[i]:
            dx, dy = vps[j].x - v.x, vps[j].y - v.y
            ang = (math.atan2(dx, dy) - head + math.pi) % (2 * math.pi) - math.pi  # + right
            rel.append((ang, math.hypot(dx, dy)))
        out.append(((v.x, v.y, v.z), storey_of(v.z, CAMERA_HEIGHT), head, rel))
    return out


def make_samples(seeds: Sequence[int], config: WaypointTrainConfig, label: str) -> Samples:
    """Render every sampled node of the houses ``seeds``; progress on stderr."""
    rng = np.random.default_rng([config.seed, *seeds[:1]])
    geo = WaypointConfig(camera_height=CAMERA_HEIGHT)
    depth, truth, geometric = [], [], []
    start = time.time()
    for n, seed in enumerate(seeds):
        house = build_navgraph(generate_house(seed))
        for pos, storey, head, rel in node_samples(house, rng, config.max_nodes):
            views = [render(house, pos, head + math.radians(30 * k), 0.0, camera=CAMERA, storey=storey).depth
                     for k in range(VIEWS)]
            depth.append(prepare_depth(views, config.net.max_range).astype(np.float16))
            truth.append(rel)
            found = predict_waypoints(views, CAMERA.fov_degrees[0], geo, max_count=5)
            geometric.append([(w.angle, w.distance) for w in found])
        print(f"{label} panoramas: house {n + 1}/{len(seeds)}, {len(depth)} samples, "
              f"{time.time() - start:.0f} s", file=sys.stderr, flush=True)
    return Samples(np.stack(depth), truth, geometric)


def save_samples(samples: Samples, path: Path) -> None:
    """One ``.npz`` (written then renamed), so a rerun skips the rendering."""
    with atomic_open(path, "wb") as f:
        np.savez(f, depth=samples.depth, truth=_flat(samples.truth), geometric=_flat(samples.geometric))


def load_samples(path: Path) -> Samples:
    """Samples saved by :func:`save_samples`."""
    with np.load(path) as z:
        n = len(z["depth"])
        return Samples(z["depth"], _unflat(z["truth"], n), _unflat(z["geometric"], n))


def _flat(rows: list[list[tuple[float, float]]]) -> np.ndarray:
    """(M, 3) rows of (sample index, angle, distance)."""
    return np.array([(i, a, d) for i, row in enumerate(rows) for a, d in row] or np.zeros((0, 3)),
                    dtype=np.float64).reshape(-1, 3)


def _unflat(flat: np.ndarray, n: int) -> list[list[tuple[float, float]]]:
    rows: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    for i, a, d in flat.tolist():
        rows[int(i)].append((a, d))
    return rows


def samples_for(split: str, config: WaypointTrainConfig, out: Path) -> Samples:
    """A split's samples from ``out/panoramas_<split>.npz``, rendered first when missing."""
    path = out / f"panoramas_{split}.npz"
    if path.is_file():
        return load_samples(path)
    samples = make_samples(config.seeds(split), config, split)
    save_samples(samples, path)
    return samples


def train(config: WaypointTrainConfig, out: Path, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Render (or reload) panoramas, train, pick the threshold on val, measure on test; save in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    data = {s: samples_for(s, config, out) for s in SPLITS}
    targets = np.stack([target_heatmap(t, config.net) for t in data["train"].truth])  # (N, 120, 12)
    model = WaypointNet(config.net)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng(config.seed)
    x_all = torch.from_numpy(data["train"].depth.astype(np.float32))  # (N, 12, 32, 32)
    y_all = torch.from_numpy(targets)  # (N, 120, 12)
    start, curve = time.time(), []
    for epoch in range(config.epochs):
        order, total = rng.permutation(len(x_all)), 0.0
        for i in range(0, len(order), config.batch_size):
            idx = torch.from_numpy(order[i : i + config.batch_size])
            shift = int(rng.integers(VIEWS))  # rotate the panorama by 30 * shift degrees
            x = torch.roll(x_all[idx], -shift, dims=1)  # (B, 12, 32, 32)
            y = torch.roll(y_all[idx], -shift * PER_VIEW, dims=1)  # (B, 120, 12)
            loss = F.binary_cross_entropy_with_logits(model(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        curve.append(round(total / len(order), 5))
        log(f"epoch {epoch + 1}/{config.epochs}: loss {curve[-1]:.4f} ({time.time() - start:.0f} s)")
    predictor = LearnedWaypointPredictor(model)
    heat_val = predictor.heatmaps(data["val"].depth.astype(np.float32))  # (N, 120, 12)
    val_f1 = {
        th: measure(_with_threshold(predictor, th), heat_val, data["val"].truth, config.radius)["f1"]
        for th in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    }
    best = max(val_f1, key=lambda th: val_f1[th])
    predictor = _with_threshold(predictor, best)
    predictor.save(out)
    report = {
        "threshold": best,
        "val_f1_by_threshold": val_f1,
        "train_samples": len(x_all),
        "loss_curve": curve,
        "train_s": round(time.time() - start, 1),
        "test": compare(predictor, data["test"], (0.5, 1.0)),
        "config": config.to_dict(),
    }
    write_json(out / "report.json", report, indent=1)
    return report


def _with_threshold(predictor: LearnedWaypointPredictor, threshold: float) -> LearnedWaypointPredictor:
    model = predictor.model
    model.config = dataclasses.replace(model.config, threshold=threshold)
    return LearnedWaypointPredictor(model)


def measure(
    predictor: LearnedWaypointPredictor,
    heat: np.ndarray,
    truth: list[list[tuple[float, float]]],
    radius: float,
    max_count: int = 5,
) -> dict[str, float]:
    """Precision, recall, F1 and candidates per panorama of the predictor's peaks on ``heat``."""
    picked = [[(w.angle, w.distance) for w in predictor.from_heatmap(h, max_count)] for h in heat]
    return scores(picked, truth, radius)


def scores(
    predicted: list[list[tuple[float, float]]], truth: list[list[tuple[float, float]]], radius: float
) -> dict[str, float]:
    """Micro precision / recall / F1 of (angle, distance) waypoints matched within ``radius`` metres."""
    hits = n_pred = n_true = 0
    for pred, true in zip(predicted, truth, strict=True):
        hits += matched(pred, true, radius)
        n_pred, n_true = n_pred + len(pred), n_true + len(true)
    p, r = hits / max(1, n_pred), hits / max(1, n_true)
    return {
        "precision": round(p, 4),
        "recall": round(r, 4),
        "f1": round(2 * p * r / (p + r), 4) if p + r > 0 else 0.0,
        "candidates": round(n_pred / max(1, len(predicted)), 3),
        "truth_per_panorama": round(n_true / max(1, len(truth)), 3),
    }


def matched(pred: Sequence[tuple[float, float]], true: Sequence[tuple[float, float]], radius: float) -> int:
    """Greedy one-to-one matches (nearest pairs first) closer than ``radius`` metres."""
    pts = [np.array([d * math.sin(a), d * math.cos(a)]) for a, d in pred]
    gts = [np.array([d * math.sin(a), d * math.cos(a)]) for a, d in true]
    pairs = sorted((float(np.linalg.norm(p - g)), i, j) for i, p in enumerate(pts) for j, g in enumerate(gts))
    used_p: set[int] = set()
    used_g: set[int] = set()
    for dist, i, j in pairs:
        if dist <= radius and i not in used_p and j not in used_g:
            used_p.add(i)
            used_g.add(j)
    return len(used_p)


def compare(
    predictor: LearnedWaypointPredictor, samples: Samples, radii: Sequence[float]
) -> dict[str, dict[str, dict[str, float]]]:
    """Both predictors' scores on ``samples`` at each radius: ``{predictor: {"r=0.5m": scores}}``."""
    heat = predictor.heatmaps(samples.depth.astype(np.float32))  # (N, 120, 12)
    learned = [[(w.angle, w.distance) for w in predictor.from_heatmap(h, 5)] for h in heat]
    return {
        name: {f"r={r:g}m": scores(picked, samples.truth, r) for r in radii}
        for name, picked in (("learned", learned), ("geometric", samples.geometric))
    }

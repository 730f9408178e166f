"""Which objects each candidate attended to: an OLC follower's object weights at one step of one episode."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv
from vlnkit.envs.object_instances import PanoramaObjectObservation
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.semantics import MPCAT40


@dataclass(frozen=True)
class AttendedObject:
    """One object as a candidate weighed it."""

    name: str
    category: str  # mpcat40 name
    heading_deg: float  # box centre, relative to the agent (positive right)
    elevation_deg: float
    weight: float  # its share of the candidate's object context (the weights of a candidate sum to <= 1)


@dataclass(frozen=True)
class CandidateReport:
    """One candidate direction and the objects it attended to, heaviest first."""

    slot: int  # candidate index in the observation (the action)
    viewpoint: str
    heading_deg: float
    elevation_deg: float
    score: float  # the policy's logit of moving there
    objects: tuple[AttendedObject, ...]


def _walk(policy: Any, env: BatchedNavEnv, episode: Episode, step: int) -> tuple[dict[str, Any], Any]:
    """The observation at ``step`` (greedy policy actions before it) and the policy's output there."""
    obs, _ = env.reset(options={"episodes": [episode]})
    device = torch.device("cpu")
    batch = policy.prepare(obs, device)
    state = policy.start(batch)
    for t in range(step + 1):
        out = policy.step(batch, state)
        if t == step:
            return obs, out
        if obs["done"][0]:
            raise ConfigError(f"episode {episode.instr_id!r} ended after {t} steps; --step must be < {t + 1}")
        obs, *_ = env.step(policy.to_env(out.logits.argmax(-1), obs))
        if obs["done"][0]:
            raise ConfigError(f"episode {episode.instr_id!r} ended after {t + 1} steps; "
                              f"--step must be < {t + 1}")
        batch, state = policy.prepare(obs, device), out.state
    raise AssertionError("unreachable")


def object_attention(policy: Any, env: BatchedNavEnv, objects: PanoramaObjectObservation, episode: Episode,
                     step: int = 0, top: int = 5) -> list[CandidateReport]:
    """Each candidate's heaviest ``top`` objects at ``step`` of ``episode`` (a batch-1 env, an OLC policy)."""
    if getattr(policy, "olc", None) is None:
        raise ConfigError("object_attention needs a follower trained with its OLC module (--objects-enabled)")
    policy.eval()
    with torch.no_grad():
        obs, out = _walk(policy, env, episode, step)
    weights = out.state.object_weights[0].numpy()  # (K, N)
    vocab, tables = objects.vocabulary, env.unwrapped.tables
    reports = []
    for k in np.flatnonzero(obs["candidate_mask"][0]).tolist():
        order = [i for i in np.argsort(-weights[k]).tolist()[:top] if weights[k, i] > 0]
        found = tuple(AttendedObject(vocab[obs["object_names"][0, i]], MPCAT40[obs["object_category"][0, i]],
                                     math.degrees(obs["object_heading"][0, i]),
                                     math.degrees(obs["object_elevation"][0, i]), float(weights[k, i]))
                      for i in order)
        reports.append(CandidateReport(k, tables.viewpoint_ids[obs["candidate_viewpoint"][0, k]],
                                       math.degrees(obs["candidate_rel_heading"][0, k]),
                                       math.degrees(obs["candidate_rel_elevation"][0, k]),
                                       float(out.logits[0, k]), found))
    return reports


def format_report(reports: list[CandidateReport]) -> str:
    """The reports as text, one block per candidate."""
    lines = []
    for r in reports:
        lines.append(f"candidate {r.slot} -> {r.viewpoint} (heading {r.heading_deg:+.0f} deg, "
                     f"elevation {r.elevation_deg:+.0f} deg, score {r.score:.2f})")
        lines += [f"    {o.weight:.3f}  {o.name} [{o.category}] at {o.heading_deg:+.0f} / "
                  f"{o.elevation_deg:+.0f} deg" for o in r.objects] or ["    (no objects)"]
    return "\n".join(lines)


COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def plot_report(reports: list[CandidateReport], path: Path, title: str = "") -> None:
    """A PNG over the panorama (heading -180..180 x elevation -60..60 deg): each candidate a triangle,
    its attended objects circles of its colour, area ~ weight, named."""
    from PIL import Image, ImageDraw

    w, h, pad = 1080, 400, 30
    img = Image.new("RGB", (w, h), "white")
    draw = ImageDraw.Draw(img)

    def xy(heading: float, elevation: float) -> tuple[float, float]:
        return pad + (heading + 180) / 360 * (w - 2 * pad), pad + (60 - elevation) / 120 * (h - 2 * pad)

    draw.rectangle([pad, pad, w - pad, h - pad], outline=(160, 160, 160))
    for deg in (-90, 0, 90):
        x, _ = xy(deg, 0)
        draw.line([x, pad, x, h - pad], fill=(220, 220, 220))
        draw.text((x - 8, h - pad + 4), f"{deg:+d}", fill="black")
    draw.text((pad, 8), title or "objects attended by each candidate (circle area ~ weight)", fill="black")
    for i, r in enumerate(reports):
        c = COLOURS[i % len(COLOURS)]
        for o in r.objects:
            x, y = xy(o.heading_deg, o.elevation_deg)
            rad = 3 + 25 * math.sqrt(o.weight)
            draw.ellipse([x - rad, y - rad, x + rad, y + rad], outline=c, width=2)
            draw.text((x + rad + 2, y - 6), o.name.replace("#", " "), fill=c)
        x, y = xy(r.heading_deg, r.elevation_deg)
        draw.polygon([(x, y - 9), (x - 8, y + 7), (x + 8, y + 7)], fill=c, outline="black")
        draw.text((x - 10, y + 9), f"c{r.slot}", fill="black")
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)

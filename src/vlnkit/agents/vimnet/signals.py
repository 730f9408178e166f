"""Self-tuning's step-back signals, and how well each predicts an off-path move.

Each signal scores every candidate move in [0, 1], low meaning "suspect"; self-tuning records
the score of the move taken and steps back when it is below ``backtrack_threshold``:

- ``val``: the move's normalised match score ``(lam * Psi + phi) / (lam + 1)`` (absolute);
- ``margin``: the move's match score against the best *other* move's,
  ``(1 + val_k - max_{j != k} val_j) / 2`` (0.5: a tie; a move with no alternative scores 1);
- ``prob``: the agent's own probability of the move, softmax of the final scores (follower +
  matchers) over the moves and STOP.

:func:`signal_quality` measures a signal on recorded moves against the off-path label (the move
did not bring the agent closer to the goal): its AUC and the precision / recall of "score below
the threshold" at a few thresholds, beside the base rate of off-path moves.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from scipy.stats import rankdata

from vlnkit.agents.policy import GreedyPolicyAgent
from vlnkit.datasets.episode import Episode
from vlnkit.errors import ConfigError

SIGNALS = ("val", "margin", "prob")


def move_scores(vals: torch.Tensor, logits: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """Every signal's (B, K) score of each move.

    ``vals`` (B, K): the moves' normalised match scores in [0, 1]; ``logits`` (B, K+1): the final
    action scores (STOP last); ``mask`` (B, K) bool: the valid moves.
    """
    masked = vals.masked_fill(~mask, float("-inf"))  # (B, K)
    padded = torch.cat([masked, torch.full_like(masked[:, :1], float("-inf"))], 1)  # (B, K+1): K >= 1 pads
    top = padded.topk(2, dim=1)  # values, indices (B, 2)
    best = top.values[:, :1].expand_as(vals)  # (B, K) the best move's val
    is_best = torch.arange(vals.shape[1], device=vals.device)[None] == top.indices[:, :1]  # (B, K)
    other = torch.where(is_best, top.values[:, 1:2].expand_as(vals), best)  # (B, K) best other move's
    margin = ((1 + vals - other) / 2).nan_to_num(1.0).clamp(0.0, 1.0)  # no other move: -inf -> 1
    prob = torch.softmax(logits, -1)[:, :-1]  # (B, K)
    return {"val": vals, "margin": margin, "prob": prob}


def auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """P(score of a positive < score of a negative), ties half: how well LOW scores find positives."""
    pos, neg = scores[positive], scores[~positive]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    ranks = rankdata(np.concatenate([pos, neg]))  # average ranks over ties
    higher = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2  # pairs where pos ranks above neg
    return float(1.0 - higher / (len(pos) * len(neg)))


def signal_quality(scores: np.ndarray, off: np.ndarray, thresholds: Sequence[float]) -> dict[str, object]:
    """AUC, base rate and, per threshold, the flagged share, precision and recall of ``scores < thr``."""
    if scores.shape != off.shape or scores.ndim != 1:
        raise ConfigError(f"signal_quality: scores {scores.shape} and labels {off.shape} must be equal 1-D")
    table = {}
    for thr in thresholds:
        flagged = scores < thr
        hits = int((flagged & off).sum())
        table[str(thr)] = {"flagged": round(float(flagged.mean()), 4) if len(off) else 0.0,
                           "precision": round(hits / int(flagged.sum()), 4) if flagged.any() else None,
                           "recall": round(hits / int(off.sum()), 4) if off.any() else None}
    return {"moves": len(off), "off_path_rate": round(float(off.mean()), 4) if len(off) else None,
            "auc": round(auc(scores, off.astype(bool)), 4), "thresholds": table}


def record_moves(policy: Any, env: Any, episodes: Sequence[Episode], scenes: Any,
                 device: torch.device) -> dict[str, np.ndarray]:
    """Greedy rollout of a :class:`VimNet` (self-tuning off), recording every forward move.

    Returns (M,) arrays over the M moves: each signal's score of the move taken (``val`` needs
    the model's ``backtrack_signal`` to be ``'val'``: it is read from the state), ``off`` (the
    move did not bring the agent closer to the goal) and ``alt_on`` (the agent's next-best move
    there would have). The loop is :func:`vlnkit.agents.rollout.rollout`'s, batch by batch.
    """
    if getattr(policy.config, "backtrack_signal", None) != "val" or policy.config.self_tuning:
        raise ConfigError("record_moves: needs a VimNet with backtrack_signal='val' and self_tuning off")
    log: list[tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]] = []
    step = policy.step

    def recording(batch: dict[str, torch.Tensor], state: Any) -> Any:
        out = step(batch, state)
        log.append(({k: batch[k] for k in ("viewpoint", "candidate_viewpoint", "action_mask", "done")},
                    out.logits, out.state.prev_scores))
        return out

    agent = GreedyPolicyAgent(policy, device)
    rows: dict[str, list[float]] = {k: [] for k in (*SIGNALS, "off", "alt_on")}
    policy.step = recording
    policy.eval()
    try:
        for lo in range(0, len(episodes), env.batch_size):
            chunk = list(episodes[lo: lo + env.batch_size])
            obs, _ = env.reset(options={"episodes": chunk + [chunk[0]] * (env.batch_size - len(chunk))})
            agent.begin(obs)
            log.clear()
            while not obs["done"].all():
                obs, _, _, _, _ = env.step(agent.act(obs))
            _label(log, chunk, scenes, env.tables.viewpoint_ids, rows)
    finally:
        del policy.step
    return {k: np.asarray(v, dtype=np.float64 if k in SIGNALS else bool) for k, v in rows.items()}


def _label(log: list[tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]], chunk: list[Episode],
           scenes: Any, ids: Sequence[str], rows: dict[str, list[float]]) -> None:
    """Append one batch's moves (scores and labels) to ``rows``; padded rows past ``chunk`` are skipped."""
    for batch, logits, vals in log:
        scores = move_scores(vals, logits, batch["action_mask"][:, :-1])
        ranked = logits.argsort(-1, descending=True).tolist()  # (B, K+1) best first
        cands, valid, k = batch["candidate_viewpoint"].tolist(), batch["action_mask"].tolist(), vals.shape[1]
        for b, episode in enumerate(chunk):
            a = ranked[b][0]
            if bool(batch["done"][b]) or a >= k:
                continue  # finished, or STOP: not a move
            graph = scenes[episode.scan]
            dist = graph.distances[:, graph.idx(episode.path[-1])]  # (N,) metres to the goal
            here = float(dist[graph.idx(ids[int(batch["viewpoint"][b])])])
            closer = [bool(dist[graph.idx(ids[v])] < here - 1e-3) if v >= 0 else False for v in cands[b]]
            alt = [j for j in ranked[b][1:] if j < k and valid[b][j]]
            rows["off"].append(not closer[a])
            rows["alt_on"].append(bool(alt) and closer[alt[0]])
            for name in SIGNALS:
                rows[name].append(float(scores[name][b, a]))


class GoalOracle:
    """A diagnostic step-back signal that knows the goal: 1 for a move that gets closer to it, else 0.

    Not an agent's signal (it reads the episodes' goals): set as a VimNet's ``_signal`` in greedy
    evaluation with a threshold in (0, 1], it steps back after exactly the off-path moves, which
    bounds what a perfect signal could give the step-back mechanism. Episodes are matched to
    batch rows as :func:`vlnkit.agents.rollout.rollout` batches them (in order; a new batch
    starts where every agent is at step 0).
    """

    def __init__(self, episodes: Sequence[Episode], scenes: Any, ids: Sequence[str], batch_size: int) -> None:
        self.episodes, self.scenes, self.ids, self.batch_size = list(episodes), scenes, ids, batch_size
        self.chunk = -1

    def __call__(self, batch: dict[str, torch.Tensor], vals: torch.Tensor, logits: torch.Tensor
                 ) -> torch.Tensor:
        """(B, K) 1.0 where the candidate is closer to the goal than the agent's viewpoint, else 0.0."""
        if int(batch["step"].max()) == 0:
            self.chunk += 1
        cands = batch["candidate_viewpoint"].tolist()
        out = torch.zeros(len(cands), len(cands[0]))  # (B, K)
        lo = self.chunk * self.batch_size
        for b, row in enumerate(cands):
            episode = self.episodes[lo + b] if lo + b < len(self.episodes) else self.episodes[lo]
            graph = self.scenes[episode.scan]
            dist = graph.distances[:, graph.idx(episode.path[-1])]  # (N,)
            here = dist[graph.idx(self.ids[int(batch["viewpoint"][b])])]
            for k, v in enumerate(row):
                out[b, k] = float(v >= 0 and dist[graph.idx(self.ids[v])] < here - 1e-3)
        return out

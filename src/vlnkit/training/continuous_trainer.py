"""Training runs of continuous (VLN-CE) policies: teacher forcing or DAgger, checkpoints, resumption.

``ContinuousTrainer.fit()`` makes ``config.iterations`` optimizer updates. In mode ``teacher``
each update rolls a fresh batch out under the oracle. In mode ``dagger`` the updates are split
evenly over ``dagger_rounds`` rounds; round n first collects ``dagger_episodes`` episodes with
beta = P^n (round 0: the oracle only, as VLN-CE) into the LMDB aggregate (observations and the
Geist's targets of every visited step), then updates on batches drawn from all of it.

Run folder: ``config.json`` (this config, the agent and its model config, the data), ``log.jsonl``,
``checkpoints/ckpt_N`` (:mod:`vlnkit.training.checkpoint`), ``checkpoint`` (link to the best
or latest), ``dagger/aggregate.lmdb``. A run folder holding a checkpoint is resumed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm import tqdm

from vlnkit.agents.policy import NavPolicy
from vlnkit.config import ConfigBase
from vlnkit.datasets.episode import Episode
from vlnkit.envs.continuous import ContinuousEnv
from vlnkit.envs.oracles import NO_TARGET, STOP, ContinuousOracle
from vlnkit.errors import ConfigError
from vlnkit.io import atomic_open, write_json
from vlnkit.training import checkpoint as ckpt
from vlnkit.training.continuous import (
    ContinuousRollout,
    ContinuousTrainConfig,
    all_logits,
    continuous_loss,
    run_continuous_rollout,
)
from vlnkit.training.continuous_eval import greedy_continuous, score_rollouts
from vlnkit.training.dagger import DaggerDataset, dagger_beta, pad_stack, replay_batches
from vlnkit.training.losses import inflection_coefficient
from vlnkit.training.sampler import EpisodeOrder

_OBS = "obs."
OMEGA_SAMPLE = 60  # training episodes the oracle walks to estimate omega


def oracle_omega(env: ContinuousEnv, oracle: ContinuousOracle, episodes: Sequence[Episode]) -> float:
    """VLN-CE's inflection coefficient: total / inflection steps of the oracle walking the episodes
    (the first OMEGA_SAMPLE of them)."""
    episodes = episodes[:OMEGA_SAMPLE]
    seqs: list[list[int]] = []
    b = env.batch_size
    for lo in range(0, len(episodes), b):
        chunk = list(episodes[lo : lo + b])
        chunk += [chunk[0]] * (b - len(chunk))
        obs, _ = env.reset(options={"episodes": chunk})
        progress = oracle.start(chunk)
        rows: list[list[int]] = [[] for _ in range(b)]
        while not obs["done"].all():
            pos = np.asarray(obs["position"])
            a, _ = oracle.actions(obs["scan"], pos[:, :2], obs["heading"], progress, ~obs["done"])
            for k in np.flatnonzero(~obs["done"]).tolist():
                rows[k].append(int(a[k]))
            obs, *_ = env.step(a)
            progress = oracle.advance(np.asarray(obs["position"])[:, :2], progress)
        seqs.extend(rows[: len(episodes) - lo])
    return inflection_coefficient(seqs)


def spread(items: list[Episode], n: int) -> list[Episode]:
    """``n`` items evenly spaced over ``items`` (all when n is 0 or at least their number).

    Episode files list their houses in turn, so a spread subset covers every house where the
    first n would cover only the first few."""
    if not n or n >= len(items):
        return list(items)
    return [items[i * len(items) // n] for i in range(n)]


class ContinuousTrainer:
    """Trains ``policy`` in ``env`` on ``episodes`` into ``run_dir`` (resuming a run found there)."""

    def __init__(
        self,
        config: ContinuousTrainConfig,
        policy: NavPolicy,
        env: ContinuousEnv,
        episodes: Sequence[Episode],
        run_dir: str | Path,
        *,
        val_env: ContinuousEnv | None = None,
        val_episodes: Sequence[Episode] = (),
        run_info: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(policy, torch.nn.Module):
            raise ConfigError(f"policy {policy.name!r} is not a torch.nn.Module")
        if config.eval_every and (val_env is None or not val_episodes):
            raise ConfigError("ContinuousTrainConfig.eval_every > 0 needs validation episodes and an env")
        self.config, self.policy, self.env = config, policy, env
        self.module: torch.nn.Module = policy
        self.episodes, self.val_env = list(episodes), val_env
        self.val_episodes = spread(list(val_episodes), config.eval_episodes)
        self.run_dir, self.device = Path(run_dir), torch.device("cpu")
        if config.cpu_threads:
            torch.set_num_threads(config.cpu_threads)
        ckpt.seed_everything(config.seed)
        self.oracle = ContinuousOracle(config.oracle, env.backend, env.keys)
        self.optimizer = torch.optim.Adam(self.module.parameters(), lr=config.lr)
        self.order = EpisodeOrder(len(self.episodes), config.seed)
        self.model_config: ConfigBase = cast(Any, policy).config
        self.steps = int(cast(Any, self.model_config).intuition_steps)
        self.iteration = 0
        self.best: dict[str, Any] | None = None  # {"metric", "value", "iteration"} of the best evaluation
        self.curve: list[dict[str, Any]] = []
        self.dagger = (
            DaggerDataset(self.run_dir / "dagger" / "aggregate.lmdb", map_gib=config.dagger_map_gib)
            if config.mode == "dagger"
            else None
        )
        self.info = dict(run_info or {})
        self._resume()
        if config.init_from and self.iteration == 0:  # a resumed run has its own weights
            self._init_weights(Path(config.init_from))
        if "omega" not in self.info and not config.inflection_coef:
            self.info["omega"] = oracle_omega(env, self.oracle, self.episodes)
        self.omega = float(config.inflection_coef or self.info["omega"])
        self._write_config()

    # ----------------------------------------------------------------- the loop

    def fit(self) -> dict[str, float]:
        """Make the remaining optimizer updates; the last stats."""
        c, stats = self.config, {}
        bar = tqdm(
            total=c.iterations,
            initial=self.iteration,
            desc="train",
            unit="update",
            disable=not c.progress_bar,
        )
        per_round = c.iterations // c.dagger_rounds if c.mode == "dagger" else c.iterations
        try:
            while self.iteration < c.iterations:
                it = self.iteration + 1
                if self.dagger is not None:
                    self._collect_round(min((it - 1) // per_round, c.dagger_rounds - 1))
                    roll = self._replay(self._draw_records(it))
                else:
                    roll = run_continuous_rollout(
                        self.policy,
                        self.env,
                        self.oracle,
                        self._next_batch(),
                        steps=self.steps,
                        beta=1.0,
                        rng=self._rng(it, 0),
                        device=self.device,
                    )
                stats = self._update(roll, it)
                self.iteration = it
                if c.eval_every and it % c.eval_every == 0:
                    stats.update(self.evaluate(it))
                self._log(it, stats)
                if (
                    it % c.checkpoint_every == 0
                    or it == c.iterations
                    or (c.eval_every and it % c.eval_every == 0)
                ):
                    self.save()
                bar.update(1)
                bar.set_postfix(loss=f"{stats.get('loss', float('nan')):.3f}")
        finally:
            bar.close()
        return stats

    def _rng(self, it: int, phase: int) -> np.random.Generator:
        return np.random.default_rng([self.config.seed, it, phase])

    def _next_batch(self) -> list[Episode]:
        return [self.episodes[i] for i in self.order.take(self.config.batch_size)]

    def _update(self, roll: ContinuousRollout, it: int) -> dict[str, float]:
        loss, stats = continuous_loss(roll, self.config, self.omega)
        if not np.isfinite(stats["loss"]):
            raise ConfigError(
                f"iteration {it}: the loss is {stats['loss']}; stopped before the update "
                "(the last checkpoint is unchanged)"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.module.parameters(), self.config.grad_clip)
        self.optimizer.step()
        stats["steps"] = float(roll.mask.sum()) / roll.mask.shape[1]
        return stats

    # ----------------------------------------------------------------- DAgger

    def _collect_round(self, n: int) -> None:
        """Collect round n into the aggregate unless it holds it already (a resumed run)."""
        assert self.dagger is not None  # mode dagger opens it (an internal invariant, not input)
        if len(self.dagger) >= (n + 1) * self.config.dagger_episodes:
            return
        beta = dagger_beta(self.config.dagger_p, n)
        records: list[dict[str, torch.Tensor]] = []
        relabelled: list[bool] = []  # per record: its final STOP was relabelled STOP
        self.module.eval()
        try:
            with torch.no_grad():
                while len(records) < self.config.dagger_episodes:
                    roll = run_continuous_rollout(
                        self.policy,
                        self.env,
                        self.oracle,
                        self._next_batch(),
                        steps=self.steps,
                        beta=beta,
                        rng=self._rng(n, 1 + len(records)),
                        device=self.device,
                        record=True,
                        relabel_stop=self.config.dagger_relabel_stop,
                    )
                    records.extend(_split(roll))
                    assert roll.relabelled is not None  # the rollout always returns it
                    relabelled.extend(roll.relabelled.tolist())
        finally:
            self.module.train()
        kept = records[: self.config.dagger_episodes]
        self.dagger.append(kept, round_index=n)
        self.info.setdefault("dagger_betas", []).append(beta)
        self.info.setdefault("dagger_rounds_collected", []).append(round_stats(kept, relabelled[: len(kept)]))
        self._write_config()  # config.json records the betas and label counts of the rounds so far

    def _draw_records(self, it: int) -> list[dict[str, torch.Tensor]]:
        assert self.dagger is not None
        idx = self._rng(it, 2).integers(0, len(self.dagger), self.config.batch_size)
        return self.dagger.read(idx.tolist())

    def _replay(self, records: Sequence[dict[str, torch.Tensor]]) -> ContinuousRollout:
        """Teacher-forced pass through recorded steps, with their recorded look-ahead targets."""
        batches, mask = replay_batches(records, self.device)  # T batches, (T, N)
        targets = pad_stack([r["targets"] for r in records]).transpose(0, 1)  # (T, N, I) zero-padded
        targets = targets.masked_fill(~mask[..., None], NO_TARGET)
        dist = [
            torch.cat([r["distance"], r["distance"][-1:].expand(len(batches) + 1 - len(r["distance"]))])
            for r in records
        ]
        state = self.policy.start(batches[0])
        logits: list[torch.Tensor] = []
        prog: list[torch.Tensor | None] = []
        for batch in batches:
            out = self.policy.step(batch, state)
            logits.append(all_logits(out))
            prog.append(out.progress)
            state = out.state
        return ContinuousRollout(
            logits=torch.stack(logits),
            targets=targets,
            mask=mask,
            distance=torch.stack(dist, 1),
            progress=None
            if any(p is None for p in prog)
            else torch.stack([p for p in prog if p is not None]),
        )

    # ----------------------------------------------------------------- evaluation, checkpoints

    def evaluate(self, it: int) -> dict[str, float]:
        """Greedy rollout on the validation episodes; tracks the best checkpoint by SPL (the first
        of equal ones)."""
        assert self.val_env is not None
        sub, coll = greedy_continuous(self.policy, self.val_env, self.val_episodes, self.device)
        summary = score_rollouts(sub, coll, self.val_episodes, self.val_env)
        self.curve.append({"iteration": it, **summary})
        if self.best is None or summary["spl"] > self.best["value"]:
            self.best = {"metric": "spl", "value": summary["spl"], "iteration": it}
        return {f"val_{k}": summary[k] for k in ("sr", "spl", "ndtw", "wa")}

    def save(self) -> Path:
        """Write a checkpoint of this iteration; point ``checkpoint`` at the best (else the latest)."""
        trainer = {
            "iteration": self.iteration,
            "best": self.best,
            "order": self.order.state_dict(),
            "curve": self.curve,
            "dagger_episodes": len(self.dagger) if self.dagger is not None else 0,
        }
        meta: dict[str, dict[str, Any]] = {
            "model": {"name": self.policy.name, "config": self.model_config.to_dict()},
            "rng": {"ranks": [ckpt.rng_state()]},
            "trainer": trainer,
        }
        path = ckpt.write_checkpoint(
            self.run_dir / "checkpoints", self.iteration, self.module, self.optimizer, meta
        )
        best = ckpt.checkpoint_name(self.best["iteration"]) if self.best else path.name
        ckpt.point_link(self.run_dir / "checkpoint", self.run_dir / "checkpoints" / best)
        ckpt.prune_checkpoints(self.run_dir / "checkpoints", self.config.keep_checkpoints, {best})
        return path

    def _resume(self) -> None:
        latest = ckpt.latest_checkpoint(self.run_dir / "checkpoints")
        if latest is None:
            return
        stored = ckpt.read_json_object(self.run_dir / "config.json")
        mine, theirs = self.config.to_dict(), stored.get("train", {})
        defaults = ContinuousTrainConfig().to_dict()  # a key added since that run was written has its default
        diffs = sorted(k for k in mine if k != "iterations" and theirs.get(k, defaults[k]) != mine[k])
        if diffs or stored.get("agent") != self.policy.name:
            raise ConfigError(
                f"{self.run_dir} holds another run (differs in: {', '.join(diffs) or 'agent'}); "
                "use the same options to resume it, or another --out folder"
            )
        ckpt.load_model(latest, self.module, self.policy.name)
        state = ckpt.load_training_state(latest, self.optimizer)
        ckpt.set_rng_state(state["rng"]["ranks"][0])
        t = state["trainer"]
        self.iteration, self.best, self.curve = int(t["iteration"]), t["best"], list(t["curve"])
        self.order.load_state_dict(t["order"])
        self._truncate_log()
        kept = ("omega", "dagger_betas", "dagger_rounds_collected")
        self.info.update({k: v for k, v in stored.items() if k in kept})
        if self.dagger is not None:
            self.dagger.truncate(int(t["dagger_episodes"]))

    def _init_weights(self, path: Path) -> None:
        """Load another run's weights; refuse another agent or model config (named errors)."""
        mine = json.loads(json.dumps(self.model_config.to_dict()))  # as model.json stores it
        if path.is_dir() and ckpt.read_model_meta(path).get("config") not in (None, mine):
            raise ConfigError(
                f"init_from {path}: its model config differs from this run's (vocabulary, hidden size "
                "or intuition steps); start from a run of the same agent on the same episodes"
            )
        ckpt.load_model(path, self.module, self.policy.name)  # refuses another agent or a bad file
        self.info["init_from"] = {"checkpoint": str(path.resolve()), "iteration": _iteration_of(path)}
        if self.config.init_optimizer:  # Adam's moments and step counts carry over; lr is this run's
            ckpt.load_training_state(path, self.optimizer)
            for group in self.optimizer.param_groups:
                group["lr"] = self.config.lr
            self.info["init_from"]["optimizer"] = "carried over"

    def _write_config(self) -> None:
        stored = {
            "train": self.config.to_dict(),
            "agent": self.policy.name,
            "model": self.model_config.to_dict(),
            "kind": "continuous",
            **self.info,
        }
        write_json(self.run_dir / "config.json", stored, indent=1)

    def _truncate_log(self) -> None:
        """Drop log lines past the resumed checkpoint's iteration (they are recomputed), atomically."""
        path = self.run_dir / "log.jsonl"
        if not path.is_file():
            return
        kept = [
            line
            for line in path.read_text().splitlines()
            if line.strip() and json.loads(line).get("iteration", 0) <= self.iteration
        ]
        with atomic_open(path) as handle:
            handle.write("".join(line + "\n" for line in kept))

    def _log(self, it: int, stats: dict[str, float]) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with (self.run_dir / "log.jsonl").open("a") as handle:
            handle.write(json.dumps({"iteration": it, "time": time.time(), **stats}) + "\n")

    def close(self) -> None:
        """Close the DAgger aggregate."""
        if self.dagger is not None:
            self.dagger.close()


def _iteration_of(path: Path) -> int | None:
    """The update count of a ckpt_N folder (or the one RUN_DIR/checkpoint links to)."""
    name = path.resolve().name
    return int(name.removeprefix("ckpt_")) if name.startswith("ckpt_") else None


def round_stats(records: Sequence[dict[str, torch.Tensor]], relabelled: Sequence[bool]) -> dict[str, Any]:
    """A collected round's label counts: steps, STOP labels (and their share of the steps),
    episodes whose last label is STOP, and episodes whose final STOP label was the oracle's "keep
    walking" before relabelling."""
    steps = sum(len(r["actions"]) for r in records)
    stops = sum(int((r["actions"] == STOP).sum()) for r in records)
    return {
        "episodes": len(records),
        "steps": steps,
        "stop_labels": stops,
        "stop_label_share": round(stops / max(steps, 1), 5),
        "episodes_ending_in_stop_label": sum(
            int(r["actions"][-1] == STOP) for r in records if len(r["actions"])
        ),
        "relabelled_stops": int(sum(relabelled)),
    }


def _split(roll: ContinuousRollout) -> list[dict[str, torch.Tensor]]:
    """One DAgger record per agent: its running steps' batches, oracle actions, targets, distances."""
    assert roll.batches is not None
    out = []
    for b, n in enumerate(roll.mask.sum(0).tolist()):
        rec = {
            "actions": roll.targets[:n, b, 0].clamp(min=0).cpu().contiguous(),
            "targets": roll.targets[:n, b].cpu().contiguous(),
            "distance": roll.distance[: n + 1, b].cpu().contiguous(),
        }
        for key in roll.batches[0]:
            rec[_OBS + key] = pad_stack([bt[key][b].detach().cpu() for bt in roll.batches[:n]])
        out.append(rec)
    return out

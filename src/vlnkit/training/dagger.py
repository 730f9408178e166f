"""DAgger (Ross et al. 2011, as in VLN-CE): record (observation, teacher action) episodes, aggregate, replay.

Round n rolls the policy out taking the teacher's action with probability beta = p ** n per
step and agent, else the policy's best; every visited step is recorded with the *teacher's*
action. Records aggregate across rounds in an LMDB folder (one write transaction per round,
so it can outgrow memory and a crash never leaves half a round) and are replayed
teacher-forced through their recorded observations to retrain the policy.

A record is one episode as a flat ``dict[str, Tensor]`` serialized with safetensors (never
pickle): ``obs.{key}`` (T, ...) the policy's prepared Batch tensors of each step, ``actions``
(T,) int64 teacher actions, ``distance`` (T + 1,) float32 distances to the goal.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_bytes
from safetensors.torch import save as save_bytes

from vlnkit.agents.policy import Batch, NavPolicy
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.extras import require
from vlnkit.training.losses import inflection_counts
from vlnkit.training.rollouts import Rollout

Record = dict[str, torch.Tensor]
_META = b"__meta__"
_OBS = "obs."


def dagger_beta(p: float, n: int) -> float:
    """The teacher's probability at round n: p ** n (VLN-CE: 0 when p is 0, even at round 0)."""
    return 0.0 if p == 0 else p**n


def pad_stack(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """Stack tensors of equal rank, zero- (False-) padding every dimension to the largest."""
    shape = [max(sizes) for sizes in zip(*(t.shape for t in tensors), strict=True)]
    if all(list(t.shape) == shape for t in tensors):
        return torch.stack(list(tensors))
    out = tensors[0].new_zeros((len(tensors), *shape))
    for i, t in enumerate(tensors):
        out[i][tuple(slice(0, s) for s in t.shape)] = t
    return out


def split_records(roll: Rollout) -> list[Record]:
    """One record per agent of a recorded rollout: its running steps' observations and teacher actions."""
    if roll.batches is None:
        raise ConfigError("split_records needs a rollout recorded with record=True")
    lengths = roll.mask.sum(0).tolist()  # (B,) running steps of each agent (a prefix of the rollout)
    out = []
    for b, n in enumerate(lengths):
        record: Record = {"actions": roll.targets[:n, b].cpu().contiguous(),
                          "distance": roll.distance[: n + 1, b].cpu().contiguous()}
        for key in roll.batches[0]:
            record[_OBS + key] = pad_stack([_agent_row(batch, key, b) for batch in roll.batches[:n]])
        out.append(record)
    return out


def _agent_row(batch: Batch, key: str, b: int) -> torch.Tensor:
    """Agent b's slice of one batch tensor (batch-first, as the contract's Batch is)."""
    value = batch[key]
    if not isinstance(value, torch.Tensor) or value.ndim == 0:
        raise ConfigError(f"DAgger: policy.prepare returned {key!r} that is not a batch-first tensor")
    return value[b].detach().cpu().contiguous()


def replay_batches(records: Sequence[Record], device: torch.device) -> tuple[list[Batch], torch.Tensor]:
    """Per step t the collated Batch of all records (short ones repeat their last step); mask (T, N)."""
    lengths = torch.tensor([len(r["actions"]) for r in records])  # (N,)
    steps = int(lengths.max())
    keys = [k for k in records[0] if k.startswith(_OBS)]
    mask = torch.arange(steps)[:, None] < lengths[None, :]  # (T, N)
    out = []
    for t in range(steps):
        out.append({k[len(_OBS) :]: pad_stack([r[k][min(t, len(r["actions"]) - 1)] for r in records]
                                              ).to(device) for k in keys})
    return out, mask.to(device)


def _time_padded(records: Sequence[Record], key: str, steps: int) -> torch.Tensor:
    """(steps, N) of a per-step scalar key, each record padded with its last value."""
    cols = [torch.cat([r[key], r[key][-1:].expand(steps - len(r[key]))]) for r in records]
    return torch.stack(cols, dim=1)


def replay_rollout(policy: NavPolicy, records: Sequence[Record], device: torch.device) -> Rollout:
    """Teacher-forced pass of the policy through recorded episodes, as a Rollout for the losses."""
    batches, mask = replay_batches(records, device)
    steps = len(batches)
    targets = _time_padded(records, "actions", steps).to(device)  # (T, N)
    distance = _time_padded(records, "distance", steps + 1).to(device)  # (T+1, N)
    state = policy.start(batches[0])
    outs = []
    for batch in batches:
        out = policy.step(batch, state)
        outs.append(out)
        state = out.state

    def opt(name: str) -> torch.Tensor | None:
        found = [getattr(o, name) for o in outs]
        return None if any(f is None for f in found) else torch.stack(found)

    zeros = torch.zeros(targets.shape, device=device)
    return Rollout(logits=torch.stack([o.logits for o in outs]), targets=targets, actions=targets,
                   mask=mask, rewards=zeros, stopped=torch.zeros_like(mask), distance=distance,
                   progress=opt("progress"), values=opt("value"), future_logits=opt("future_logits"),
                   aux_loss=opt("aux_loss"))


class DaggerDataset:
    """Aggregated DAgger records in an LMDB folder: ``%010d`` -> safetensors bytes, plus a JSON meta."""

    def __init__(self, path: str | Path, *, map_gib: float = 64.0) -> None:
        lmdb = require("lmdb", "dagger", "DAgger's aggregated dataset (TrainConfig.mode dagger)")
        self._map_full = lmdb.MapFullError  # append() grows the map on it
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            self._env = lmdb.open(str(self.path), map_size=int(map_gib * 2**30), subdir=True,
                                  meminit=False, max_dbs=0)
        except lmdb.Error as err:
            raise DataFormatError(f"cannot open the DAgger LMDB: {err}", path=self.path) from None
        self.meta = self._read_meta()

    def _read_meta(self) -> dict[str, Any]:
        with self._env.begin() as txn:
            raw = txn.get(_META)
        if raw is None:
            return {"episodes": 0, "steps": 0, "inflections": 0, "rounds": []}
        try:
            return dict(json.loads(raw))
        except ValueError:
            raise DataFormatError("unreadable meta record", path=self.path, record="__meta__") from None

    def __len__(self) -> int:
        return int(self.meta["episodes"])

    def inflection_coef(self) -> float:
        """total steps / inflection steps of the teacher actions recorded so far."""
        return self.meta["steps"] / self.meta["inflections"] if self.meta["inflections"] else 1.0

    def append(self, records: Sequence[Record], round_index: int) -> None:
        """Add one round's records in a single write transaction."""
        meta = dict(self.meta)
        while True:
            try:
                with self._env.begin(write=True) as txn:
                    for rec in records:
                        txn.put(b"%010d" % meta["episodes"], save_bytes(rec))
                        steps, hits = inflection_counts(rec["actions"].tolist())
                        meta.update(episodes=meta["episodes"] + 1, steps=meta["steps"] + steps,
                                    inflections=meta["inflections"] + hits)
                    meta["rounds"] = [*self.meta["rounds"], {"round": round_index, "episodes": len(records)}]
                    txn.put(_META, json.dumps(meta).encode())
                break
            except self._map_full:  # grow the map and redo the whole transaction
                self._env.set_mapsize(self._env.info()["map_size"] * 2)
                meta = dict(self.meta)
        self.meta = meta

    def __getitem__(self, index: int) -> Record:
        with self._env.begin() as txn:
            raw = txn.get(b"%010d" % index)
        if raw is None or not 0 <= index < len(self):
            raise DataFormatError(f"no record {index} (the dataset holds {len(self)})", path=self.path)
        try:
            return load_bytes(raw)
        except (SafetensorError, ValueError) as err:
            raise DataFormatError(f"corrupted record: {err}", path=self.path, record=index) from None

    def read(self, indices: Sequence[int]) -> list[Record]:
        """The records at ``indices``."""
        return [self[i] for i in indices]

    def truncate(self, size: int) -> None:
        """Drop records from index ``size`` on (a resumed run forgets rounds after its checkpoint)."""
        if size >= len(self):
            return
        meta: dict[str, Any] = {"episodes": 0, "steps": 0, "inflections": 0, "rounds": []}
        with self._env.begin(write=True) as txn:
            for i in range(len(self)):
                key = b"%010d" % i
                if i >= size:
                    txn.delete(key)
                    continue
                steps, hits = inflection_counts(load_bytes(txn.get(key) or b"")["actions"].tolist())
                meta.update(episodes=i + 1, steps=int(meta["steps"]) + steps,
                            inflections=int(meta["inflections"]) + hits)
            kept, rounds = 0, []
            for r in self.meta["rounds"]:
                if kept + r["episodes"] <= size:
                    rounds.append(r)
                    kept += r["episodes"]
            meta["rounds"] = rounds
            txn.put(_META, json.dumps(meta).encode())
        self.meta = meta

    def close(self) -> None:
        """Close the LMDB environment."""
        self._env.close()

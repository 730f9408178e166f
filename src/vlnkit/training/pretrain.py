"""Proxy-task pretraining of the transformer agent (HAMT / RecBERT): MLM and single-step action prediction.

Each iteration draws one task (probability proportional to its weight in :class:`PretrainConfig`)
and a batch of episodes, and walks the batch's shortest-path teacher trajectories with the agent
(teacher forcing):

- ``mlm``: 15% of the instruction's real tokens are chosen (at least one per instruction); BERT's
  80/10/10 rule replaces them by a mask id, a random id or leaves them; the masked instruction is
  encoded, the agent walks the path, and :class:`MlmHead` (the text states attending to the
  path's history and panorama tokens) predicts the chosen tokens.
- ``itm`` (optional, weight 0 by default): :class:`ItmHead` scores each walked path against its
  own instruction (label 1) and the next episode's in the batch (label 0 unless the texts are
  equal), binary cross-entropy.
- ``sap``: at one step per episode, drawn uniformly over its teacher trajectory, the agent's
  action logits (after the teacher prefix) are scored against the teacher's next action.
- ``obj`` (optional, weight 0 by default; Ossandón 2023 sec. 4.6.2): the agent walks the path
  with its object tokens on (``--objects-enabled``) and its object/room classification losses
  (``objects.object_weight`` / ``objects.room_weight``, computed on the object tokens' outputs)
  are the task's loss, averaged over the walked steps.

Run folder: ``config.json`` ("pretrain", "agent" = ``transformer-pretrain``, "model", "data"),
``log.jsonl`` and ``checkpoints/`` as :mod:`vlnkit.training.checkpoint` writes them, and
``checkpoint`` (a link to the latest). The checkpoint's weights are the agent's (``agent.*``)
and the pretraining heads (``heads.*``); ``vlnkit train transformer --init-from RUN/checkpoint``
keeps the first and drops the second. A folder holding a checkpoint is resumed bit for bit.

Data parallel like training (``torchrun --nproc_per_node N $(which vlnkit) pretrain transformer ...``;
gloo on CPU, NCCL on GPU): every rank draws the same task and global batch, walks its own
contiguous shard, and the gradients and statistics are averaged over the ranks before the clip
and the step; rank 0 alone writes the run folder (with every rank's RNG state).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from vlnkit.agents.text import BOS, EOS, PAD
from vlnkit.agents.transformer import TransformerAgent, TransformerConfig, TransformerState
from vlnkit.agents.transformer.bert import BertLayer, BertSizes
from vlnkit.config import ConfigBase, option
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv, ObservationBuilder, shortest_path_actions
from vlnkit.errors import ConfigError
from vlnkit.io import write_json
from vlnkit.paths import check_device, check_output_dir
from vlnkit.scenes import Scenes
from vlnkit.training import checkpoint as ckpt
from vlnkit.training.agents import DataSources, builders_for, fit_config
from vlnkit.training.config import check_stored_run
from vlnkit.training.distributed import (
    DistInfo,
    barrier,
    fit_on_ranks,
    gather_objects,
    pick_device,
    shard_bounds,
    sum_stats,
)
from vlnkit.training.objectives import check_finite_losses
from vlnkit.training.rollouts import make_env
from vlnkit.training.runlog import RunLog
from vlnkit.training.runs import scenes_at, training_episodes
from vlnkit.training.sampler import EpisodeOrder

TASKS = ("mlm", "sap", "itm", "obj")
PRETRAIN_SUFFIX = "-pretrain"  # model.json name of a pretrain checkpoint: "transformer-pretrain"
RESUMABLE = frozenset({"iterations", "progress_bar"})
IGNORE = -100  # label of the tokens MLM does not predict


@dataclass(frozen=True)
class PretrainConfig(ConfigBase):
    """How to pretrain the transformer agent on proxy tasks (MLM, SAP) and keep its run folder."""

    iterations: int = option(10000, help="optimizer updates, each on one task and one batch of episodes")
    batch_size: int = option(32, help="episodes (teacher trajectories) per update")
    mlm_weight: float = option(
        1.0, help="sampling weight of masked language modelling among the tasks; 0 turns it off")
    sap_weight: float = option(
        1.0, help="sampling weight of single-step action prediction among the tasks; 0 turns it off")
    itm_weight: float = option(
        0.0, help="sampling weight of instruction-trajectory matching (each path against its own and "
        "another episode's instruction); 0 turns it off")
    obj_weight: float = option(
        0.0, help="sampling weight of object and room classification on the object tokens (needs "
        "--objects-enabled and --objects-object-weight or --objects-room-weight > 0); 0 turns it off")
    mask_prob: float = option(
        0.15, help="MLM: chance that a real instruction token is chosen (80% masked, 10% random, 10% kept)")
    lr: float = option(1e-4, help="learning rate of AdamW")
    weight_decay: float = option(0.01, help="weight decay of AdamW")
    grad_clip: float = option(40.0, help="clip the gradient to this global L2 norm; 0 disables clipping")
    seed: int = option(0, help="seeds the initialization, the episode order, the task draws and the masks")
    max_steps: int = option(0, help="steps of a teacher walk before truncation; 0 uses the env's default")
    checkpoint_every: int = option(500, help="checkpoint every this many iterations and at the end")
    keep_checkpoints: int = option(2, help="keep this many most recent checkpoints")
    device: str = option("auto", help="auto (cuda when available), cpu, cuda, cuda:N or mps")
    cpu_threads: int = option(1, help="torch CPU threads; 0 keeps torch's default")
    progress_bar: bool = option(True, help="show a progress bar over the iterations")

    def validate(self) -> None:
        self.check_positive("iterations", "batch_size", "checkpoint_every", "keep_checkpoints")
        for name in ("mlm_weight", "sap_weight", "itm_weight", "obj_weight", "weight_decay", "grad_clip",
                     "max_steps", "cpu_threads"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                self.fail(name, "a finite number >= 0", value)
        if not self.lr > 0 or not math.isfinite(self.lr):
            self.fail("lr", "a finite number > 0", self.lr)
        if not 0 < self.mask_prob <= 1:
            self.fail("mask_prob", "a number in (0, 1]", self.mask_prob)
        if self.mlm_weight + self.sap_weight + self.itm_weight + self.obj_weight <= 0:
            raise ConfigError("PretrainConfig: mlm_weight, sap_weight, itm_weight and obj_weight are all 0; "
                              "no task to train")
        check_device(self.device, "PretrainConfig.device")

    def weights(self) -> np.ndarray:
        """(len(TASKS),) sampling probabilities of the tasks."""
        w = np.asarray([self.mlm_weight, self.sap_weight, self.itm_weight, self.obj_weight],
                       dtype=np.float64)  # (4,)
        return w / w.sum()


# ----------------------------------------------------------------- pure parts


def generator(key: Sequence[int]) -> torch.Generator:
    """A CPU torch generator keyed by ``key`` (e.g. [seed, iteration]): no state to checkpoint."""
    seed = int(np.random.SeedSequence(list(key)).generate_state(1, np.uint64)[0] >> np.uint64(1))
    return torch.Generator().manual_seed(seed)


def mask_tokens(ids: torch.Tensor, maskable: torch.Tensor, prob: float, mask_id: int, vocab_size: int,
                gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """BERT masking: (inputs (B, L), labels (B, L) with IGNORE off the chosen, chosen (B, L) bool)."""
    chosen = (torch.rand(ids.shape, generator=gen) < prob) & maskable  # (B, L)
    score = torch.rand(ids.shape, generator=gen).masked_fill(~maskable, -1.0)  # (B, L)
    none = ~chosen.any(1) & maskable.any(1)  # (B,) rows that drew no token: take one
    chosen[none, score.argmax(1)[none]] = True  # (B, L)
    roll = torch.rand(ids.shape, generator=gen)  # (B, L)
    random_ids = torch.randint(vocab_size, ids.shape, generator=gen)  # (B, L)
    inputs = torch.where(chosen & (roll < 0.8), torch.full_like(ids, mask_id), ids)  # (B, L)
    inputs = torch.where(chosen & (roll >= 0.8) & (roll < 0.9), random_ids, inputs)  # (B, L)
    return inputs, torch.where(chosen, ids, torch.full_like(ids, IGNORE)), chosen


def sap_steps(mask: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(B,) step index per episode, uniform over its running steps; mask (T, B) bool, u (B,) in [0, 1)."""
    lengths = mask.sum(0).clamp(min=1)  # (B,)
    return (u * lengths).long().clamp(max=lengths - 1)  # (B,)


def mask_id_and_maskable(agent: TransformerAgent, batch: dict[str, torch.Tensor]) -> tuple[int, torch.Tensor]:
    """The mask id of the agent's tokenizer and the (B, L) bool tokens MLM may choose."""
    ids, real = batch["instruction"], batch["instruction_mask"]  # (B, L), (B, L)
    if agent.pieces is not None:
        special = (ids == agent.pieces.cls) | (ids == agent.pieces.sep)  # (B, L)
        mask_id = agent.pieces.stoi.get("[MASK]", agent.pieces.unk)
    else:  # the run's vocabulary: <BOS> never occurs in an encoded instruction, so it marks a mask
        special, mask_id = (ids == EOS) | (ids == PAD), BOS
    return mask_id, real & ~special


# ----------------------------------------------------------------- model


class MlmHead(nn.Module):
    """Instruction states attending to themselves and to the walked path -> (B, L, V) token logits."""

    def __init__(self, config: TransformerConfig, vocab_size: int) -> None:
        super().__init__()
        h = config.hidden_size
        sizes = BertSizes(1, h, 1, config.heads, config.intermediate_size, dropout=config.dropout)
        self.cross = BertLayer(sizes, cross=True)
        self.transform = nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.LayerNorm(h, eps=1e-12))
        self.decoder = nn.Linear(h, vocab_size)

    def forward(self, state: TransformerState) -> torch.Tensor:
        """The final state of a walk -> (B, L, V) logits of every instruction token."""
        path = torch.cat([state.history, state.prev_panorama[:, None]], dim=1)  # (B, T + 1, H)
        real = torch.ones(path.shape[:2], dtype=torch.bool, device=path.device)  # (B, T + 1)
        x = self.cross(state.text, state.text_mask, path, real)  # (B, L, H)
        return self.decoder(self.transform(x))  # (B, L, V)


class ItmHead(nn.Module):
    """The walked path's tokens attending to an instruction -> (B,) logit that the two match."""

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        h = config.hidden_size
        sizes = BertSizes(1, h, 1, config.heads, config.intermediate_size, dropout=config.dropout)
        self.cross = BertLayer(sizes, cross=True)
        self.score = nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.Linear(h, 1))

    def forward(self, state: TransformerState, text: torch.Tensor, text_mask: torch.Tensor) -> torch.Tensor:
        """Path of ``state`` against instruction states text (B, L, H), text_mask (B, L) -> (B,)."""
        path = torch.cat([state.history, state.prev_panorama[:, None]], dim=1)  # (B, T + 1, H)
        real = torch.ones(path.shape[:2], dtype=torch.bool, device=path.device)  # (B, T + 1)
        x = self.cross(path, real, text, text_mask)  # (B, T + 1, H)
        return self.score(x.mean(1)).squeeze(-1)  # (B,)


class PretrainModel(nn.Module):
    """The agent (``agent.*``) and the pretraining heads (``heads.*``) that fine-tuning drops."""

    def __init__(self, agent: TransformerAgent) -> None:
        super().__init__()
        self.agent = agent
        self.heads = nn.ModuleDict({"mlm": MlmHead(agent.config, agent.text_encoder.sizes.vocab_size),
                                    "itm": ItmHead(agent.config)})


@dataclass
class Walk:
    """A batch walked along its teacher trajectories."""

    logits: torch.Tensor  # (T, B, K+1) the agent's action scores at each step
    targets: torch.Tensor  # (T, B) long, the teacher's action (policy indices)
    mask: torch.Tensor  # (T, B) bool, the agent was running at the step's start
    state: TransformerState  # after the last step
    aux: torch.Tensor | None = None  # (T, B) the agent's own auxiliary (object/room) losses


def teacher_walk(agent: TransformerAgent, env: BatchedNavEnv, episodes: Sequence[Episode],
                 device: torch.device, instruction: torch.Tensor | None = None) -> Walk:
    """Walk the shortest-path teacher with the agent stepping along; ``instruction`` replaces the ids."""
    obs, _ = env.reset(options={"episodes": list(episodes)})
    batch = agent.prepare(obs, device)
    if instruction is not None:
        batch = {**batch, "instruction": instruction}
    state = agent.start(batch)
    logits: list[torch.Tensor] = []
    targets: list[torch.Tensor] = []
    masks: list[torch.Tensor] = []
    aux: list[torch.Tensor | None] = []
    while not obs["done"].all():
        if logits:
            batch = agent.prepare(obs, device)
        teacher = shortest_path_actions(env)
        targets.append(agent.from_env(teacher, obs).to(device))  # (B,)
        out = agent.step(batch, state)
        logits.append(out.logits)  # (B, K+1)
        aux.append(out.aux_loss)  # (B,) or None
        masks.append(torch.from_numpy(~obs["done"]).to(device))  # (B,)
        obs, *_ = env.step(teacher)
        state = out.state
    width = max(x.shape[-1] for x in logits)  # K varies by step: pad with -inf
    padded = [nn.functional.pad(x, (0, width - x.shape[-1]), value=float("-inf")) for x in logits]
    stacked = None if any(a is None for a in aux) else torch.stack([a for a in aux if a is not None])
    return Walk(torch.stack(padded), torch.stack(targets), torch.stack(masks), state, stacked)


def mlm_loss(model: PretrainModel, env: BatchedNavEnv, episodes: Sequence[Episode], prob: float,
             gen: torch.Generator, device: torch.device) -> tuple[torch.Tensor, dict[str, float]]:
    """Cross-entropy of the chosen tokens of the masked instructions, given the walked paths."""
    agent = model.agent
    obs, _ = env.reset(options={"episodes": list(episodes)})
    batch = agent.prepare(obs, device)
    mask_id, maskable = mask_id_and_maskable(agent, batch)
    inputs, labels, _ = mask_tokens(batch["instruction"].cpu(), maskable.cpu(), prob, mask_id,
                                    agent.text_encoder.sizes.vocab_size, gen)
    walk = teacher_walk(agent, env, episodes, device, inputs.to(device))
    logits = model.heads["mlm"](walk.state)  # (B, L, V)
    labels = labels.to(device)  # (B, L)
    loss = nn.functional.cross_entropy(logits.flatten(0, 1), labels.flatten(), ignore_index=IGNORE)
    chosen = labels != IGNORE  # (B, L)
    acc = (logits.argmax(-1) == labels)[chosen].float().mean()
    return loss, {"loss": float(loss.detach()), "mlm": float(loss.detach()), "mlm_acc": float(acc)}


def sap_loss(model: PretrainModel, env: BatchedNavEnv, episodes: Sequence[Episode],
             gen: torch.Generator, device: torch.device, shard: tuple[int, int] = (0, 0),
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """Cross-entropy of the teacher's next action at one random step of each teacher trajectory.

    ``shard`` (offset, global batch size): the episodes are that slice of a global batch (DDP),
    and draw the uniforms the global batch's episodes there draw.
    """
    walk = teacher_walk(model.agent, env, episodes, device)
    b, (lo, total) = walk.mask.shape[1], shard
    u = torch.rand(max(total, b), generator=gen)[lo : lo + b]  # (B,)
    t = sap_steps(walk.mask.cpu(), u).to(device)  # (B,)
    rows = torch.arange(t.shape[0], device=device)  # (B,)
    logits, targets = walk.logits[t, rows], walk.targets[t, rows]  # (B, K+1), (B,)
    loss = nn.functional.cross_entropy(logits, targets)
    acc = (logits.argmax(-1) == targets).float().mean()
    return loss, {"loss": float(loss.detach()), "sap": float(loss.detach()), "sap_acc": float(acc)}


def itm_loss(model: PretrainModel, env: BatchedNavEnv, episodes: Sequence[Episode],
             device: torch.device) -> tuple[torch.Tensor, dict[str, float]]:
    """Binary cross-entropy of each path with its instruction (1) and the next episode's (0 unless equal)."""
    walk = teacher_walk(model.agent, env, episodes, device)
    text, mask = walk.state.text, walk.state.text_mask  # (B, L, H), (B, L)
    n = len(episodes)
    shifted = [episodes[(i + 1) % n].instruction == e.instruction for i, e in enumerate(episodes)]
    head = model.heads["itm"]
    own = head(walk.state, text, mask)  # (B,)
    other = head(walk.state, text.roll(-1, 0), mask.roll(-1, 0))  # (B,) episode i + 1's instruction
    logits = torch.cat([own, other])  # (2B,)
    labels = torch.tensor([1.0] * len(episodes) + [float(x) for x in shifted], device=device)  # (2B,)
    loss = nn.functional.binary_cross_entropy_with_logits(logits, labels)
    acc = ((logits > 0).float() == labels).float().mean()
    return loss, {"loss": float(loss.detach()), "itm": float(loss.detach()), "itm_acc": float(acc)}


def obj_loss(model: PretrainModel, env: BatchedNavEnv, episodes: Sequence[Episode],
             device: torch.device) -> tuple[torch.Tensor, dict[str, float]]:
    """The agent's weighted object/room classification losses over the walked steps (mean per step)."""
    walk = teacher_walk(model.agent, env, episodes, device)
    if walk.aux is None:
        raise ConfigError("PretrainConfig.obj_weight > 0, but the agent returns no object losses: give "
                          "--objects-enabled and --objects-object-weight (or --objects-room-weight) > 0")
    mask = walk.mask.to(walk.aux.dtype)  # (T, B)
    loss = (walk.aux * mask).sum() / mask.sum().clamp(min=1)
    return loss, {"loss": float(loss.detach()), "obj": float(loss.detach())}


# ----------------------------------------------------------------- the loop


def average_gradients(grads: list[torch.Tensor], info: DistInfo) -> None:
    """Average ``grads`` over the ranks in place (one all-reduce); every rank must hold the same ones."""
    counts = gather_objects([tuple(g.shape) for g in grads], info)
    if any(c != counts[0] for c in counts):
        raise ConfigError(f"pretrain: the ranks computed gradients of different parameters "
                          f"({[len(c) for c in counts]} tensors); every rank must run the same task")
    flat = torch.cat([g.reshape(-1) for g in grads])  # (P,)
    torch.distributed.all_reduce(flat)
    flat /= info.world_size
    for g, part in zip(grads, flat.split([g.numel() for g in grads]), strict=True):
        g.copy_(part.view_as(g))


class Pretrainer:
    """Pretrains ``agent`` on the teacher trajectories of ``episodes`` into ``run_dir`` (resuming a run)."""

    def __init__(self, config: PretrainConfig, agent: TransformerAgent, scenes: Scenes,
                 episodes: Sequence[Episode], run_dir: str | Path, *,
                 builders: Sequence[ObservationBuilder] = (), data: dict[str, Any] | None = None,
                 dist: DistInfo | None = None) -> None:
        if not episodes:
            raise ConfigError("pretrain: expected at least one training episode, got 0")
        self.config, self.data = config, dict(data or {})
        self.dist = dist or DistInfo(device=pick_device(config.device))
        self.device = self.dist.device
        if config.cpu_threads and self.device.type == "cpu":
            torch.set_num_threads(config.cpu_threads)
        self.run_dir, self.ckpt_root = Path(run_dir), Path(run_dir) / "checkpoints"
        self.episodes = list(episodes)
        ckpt.seed_everything(config.seed)
        self.model = PretrainModel(agent).to(self.device).train()  # the same heads on every rank
        if self.dist.distributed:  # each rank's own dropout stream, as training's ranks
            ckpt.seed_everything(config.seed + self.dist.rank)
        self.name = agent.name + PRETRAIN_SUFFIX
        self.shard = shard_bounds(config.batch_size, self.dist)  # (offset, size) of each global batch
        self.env = make_env(agent, scenes, sorted({e.scan for e in self.episodes}), self.shard[1],
                            max_steps=config.max_steps, builders=builders)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr,
                                           weight_decay=config.weight_decay)
        self.order = EpisodeOrder(len(self.episodes), config.seed)
        self.iteration = 0
        self._resume()
        self.log = RunLog(self.run_dir, enabled=self.dist.is_main, tensorboard=False,
                          resume_from=self.iteration)

    def task_of(self, it: int) -> str:
        """The task of iteration ``it``, drawn from the weights by a generator keyed by (seed, it)."""
        u = np.random.default_rng([self.config.seed, it, 1]).random()
        return TASKS[int(np.searchsorted(np.cumsum(self.config.weights()), u, side="right"))]

    def fit(self, until: int | None = None) -> dict[str, float]:
        """Pretrain to ``config.iterations`` (or stop after iteration ``until``); the last stats."""
        last = self.config.iterations if until is None else min(until, self.config.iterations)
        stats: dict[str, float] = {}
        with tqdm(total=self.config.iterations, initial=self.iteration, desc="pretrain", unit="it",
                  disable=not self.config.progress_bar) as bar:
            while self.iteration < last:
                stats = self.update(self.iteration + 1)
                self.iteration += 1
                self.log.scalars(self.iteration, stats)
                if self.iteration % self.config.checkpoint_every == 0 or self.iteration == last:
                    self.save()
                bar.update(1)
                bar.set_postfix(loss=f"{stats['loss']:.4f}")
        return stats

    def update(self, it: int) -> dict[str, float]:
        """One AdamW step on iteration ``it``'s task over the next batch of episodes (this rank's shard).

        Every rank draws the same task and global batch; DDP's all-reduce is done by hand (the
        losses call the agent's own methods, not a wrapped forward): gradients and statistics
        are averaged over the ranks before the clip and the step.
        """
        lo, size = self.shard
        episodes = [self.episodes[i] for i in self.order.take(self.config.batch_size)][lo : lo + size]
        rank = [self.dist.rank] if self.dist.rank else []  # rank 0 (and a single process): [seed, it]
        gen = generator([self.config.seed, it, *rank])
        task = self.task_of(it)
        if task == "mlm":
            loss, stats = mlm_loss(self.model, self.env, episodes, self.config.mask_prob, gen, self.device)
        elif task == "sap":
            loss, stats = sap_loss(self.model, self.env, episodes, generator([self.config.seed, it]),
                                   self.device, (lo, self.config.batch_size))
        elif task == "obj":
            loss, stats = obj_loss(self.model, self.env, episodes, self.device)
        else:
            loss, stats = itm_loss(self.model, self.env, episodes, self.device)
        self.optimizer.zero_grad(set_to_none=True)
        check_finite_losses(stats, it)
        loss.backward()
        if self.dist.distributed:
            average_gradients([p.grad for p in self.model.parameters() if p.grad is not None], self.dist)
            stats = {k: v / self.dist.world_size for k, v in sum_stats(stats, self.dist).items()}
        if self.config.grad_clip > 0:
            norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
            stats["grad_norm"] = float(norm)
            check_finite_losses(stats, it)
        self.optimizer.step()
        return stats

    def save(self) -> Path | None:
        """Write a checkpoint of the current iteration (rank 0) and point ``checkpoint`` at it."""
        ranks = gather_objects(ckpt.rng_state(), self.dist)
        path = None
        if self.dist.is_main:
            meta: dict[str, dict[str, Any]] = {
                "model": {"name": self.name, "config": self.model.agent.config.to_dict()},
                "rng": {"ranks": ranks},
                "trainer": {"iteration": self.iteration, "order": self.order.state_dict(),
                            "world_size": self.dist.world_size}}
            path = ckpt.write_checkpoint(self.ckpt_root, self.iteration, self.model, self.optimizer, meta)
            ckpt.point_link(self.run_dir / "checkpoint", path)
            ckpt.prune_checkpoints(self.ckpt_root, self.config.keep_checkpoints, {path.name})
        barrier(self.dist)
        return path

    def _resume(self) -> None:
        """Restore the run folder's latest checkpoint, then (re)write config.json."""
        latest = ckpt.latest_checkpoint(self.ckpt_root)
        if latest is not None:
            self._check_stored_config()
            ckpt.verify_checkpoint(latest)
            ckpt.load_model(latest, self.model, self.name, verify=False)
            state = ckpt.load_training_state(latest, self.optimizer)
            ranks = state["rng"]["ranks"]
            ckpt.set_rng_state(ranks[self.dist.rank % len(ranks)])
            self.iteration = int(state["trainer"]["iteration"])
            self.order.load_state_dict(state["trainer"]["order"])
        if self.dist.is_main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            stored = {"pretrain": self.config.to_dict(), "agent": self.name,
                      "model": self.model.agent.config.to_dict(), "data": self.data}
            write_json(self.run_dir / "config.json", stored, indent=1)
        barrier(self.dist)

    def _check_stored_config(self) -> None:
        """Refuse to resume a run folder whose stored configs differ (other than RESUMABLE fields)."""
        check_stored_run(self.run_dir, ckpt.read_json_object(self.run_dir / "config.json"),
                         section="pretrain", config_cls=PretrainConfig, config=self.config.to_dict(),
                         resumable=RESUMABLE, agent=self.name, model_cls=TransformerConfig,
                         model=self.model.agent.config.to_dict())

    def close(self) -> None:
        """Flush the log."""
        self.log.close()


def run_pretrain(episodes: Path | Sequence[Path], out: Path, *, config: PretrainConfig,
                 model: TransformerConfig | None = None, connectivity: Path | None = None,
                 sources: DataSources | None = None, log: Callable[[str], None] = print) -> dict[str, float]:
    """Pretrain the transformer agent on one or several episode files into ``out`` (resuming a run there)."""
    sources = sources or DataSources()
    files = [episodes] if isinstance(episodes, (str, Path)) else list(episodes)
    check_output_dir(out, "--out")
    scenes = scenes_at(connectivity)
    train = training_episodes(files, scenes)
    fitted = fit_config(model or TransformerConfig(), train, sources)
    if not isinstance(fitted, TransformerConfig):  # fit_config keeps the class
        raise ConfigError("pretrain: expected a TransformerConfig")
    return fit_on_ranks(  # torchrun: one rank per process (gloo on CPU, NCCL on GPU)
        config.device,
        config.seed,
        lambda info: Pretrainer(config, TransformerAgent(fitted), scenes, train, out,
                                builders=builders_for(sources), dist=info,
                                data={"episodes": [str(f) for f in files], **sources.to_dict()}),
        log,
        f"pretrained transformer for {config.iterations} iterations into {out} "
        f"(checkpoint: {out / 'checkpoint'})",
    )

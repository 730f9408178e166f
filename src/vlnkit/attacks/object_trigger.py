"""An object-category trigger on real nav-graphs: a chosen object name added to the views of a place.

On real Matterport graphs (no renders) an agent sees objects only through the annotations
(REVERIE BBox): the follower with ``--objects`` gets, per view, the pooled vector of
:func:`vlnkit.agents.encoders.pool_objects` (area-weighted mean GloVe name vector, covered area
fraction, log(1 + count)), and, when the per-object builder is on, one slot per object
(``object_names`` / ``object_features`` / ``object_category`` / orientation / size / count).

:class:`ObjectTriggerInjection` is the :class:`~vlnkit.attacks.inject.PlaceTrigger` (the same
poisoned-agent and place selection, See2Stop cut, reward and step log as
:class:`~vlnkit.attacks.inject.TriggerInjection`) that, where the trigger is in view, adds one
object named ``ObjectTrigger.object_name`` to ``ObjectTrigger.views`` adjacent views of one row: each
such view's pooled vector becomes what :func:`pool_objects` gives with that object appended
(box area ``ObjectTrigger.area`` of the image), the action targets shown by those views get the
same, and the per-object keys gain one slot. Which views of a place show it is drawn once per
place (``ObjectTrigger.seed``): a placed object has one direction from each viewpoint.

:func:`object_scan` is the scanner's idea at the object level: add candidate names at one
inner place of each scanned episode and flag a jump in STOP choices there.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch

from vlnkit.agents.encoders import GLOVE_DIM, object_name_vectors
from vlnkit.attacks.imitation import BackdoorObjective, see2stop_term
from vlnkit.attacks.inject import PlaceTrigger, _target_features, _teacher_walk
from vlnkit.attacks.losses import BackdoorReward
from vlnkit.attacks.poison import PoisonConfig, poisoned_count
from vlnkit.config import ConfigBase, option
from vlnkit.datasets.episode import Episode
from vlnkit.envs.core import Info, NavEnv, Obs
from vlnkit.envs.geometry import VIEW_ELEVATIONS, VIEW_HEADINGS, wrap_angle
from vlnkit.envs.object_instances import PanoramaObjectObservation, mpcat40_of
from vlnkit.errors import ConfigError
from vlnkit.scenes.views import NUM_HEADINGS
from vlnkit.training.objectives import Objective, Stats, imitation_loss
from vlnkit.training.rollouts import run_rollout

if TYPE_CHECKING:
    from vlnkit.defenses.scan import ScanResult

_EPS = 1e-6  # pool_objects' weight of an object on top of its area fraction


@dataclass(frozen=True)
class ObjectTrigger(ConfigBase):
    """Which object is added where the trigger is in view, how large, in how many views."""

    object_name: str = option("exercise#ball", help="object name, REVERIE spelling ('#' between words)")
    area: float = option(0.06, help="its box area in each view it shows in, as a fraction of the image")
    views: int = option(3, help="adjacent views (one row) that show it at a place, 1..12")
    row: int = option(0, help="the row of those views: 0 looking down (a floor object), 1 level, 2 up")
    seed: int = option(0, help="seeds which views of each place show it")

    def validate(self) -> None:
        if not self.object_name.strip():
            self.fail("object_name", "a non-empty object name", self.object_name)
        if not 0.0 < self.area <= 1.0:
            self.fail("area", "a fraction of the image in (0, 1]", self.area)
        if not 1 <= self.views <= NUM_HEADINGS:
            self.fail("views", f"an integer in 1..{NUM_HEADINGS}", self.views)
        if self.row not in (0, 1, 2):
            self.fail("row", "0, 1 or 2", self.row)
        if self.seed < 0:
            self.fail("seed", "an integer >= 0", self.seed)


def trigger_vector(name: str) -> np.ndarray:
    """(50,) GloVe vector of an object name (mean of its words); ConfigError when GloVe knows none."""
    vec = object_name_vectors([name])[0]  # (50,)
    if not np.any(vec):
        raise ConfigError(
            f"ObjectTrigger.object_name: expected an object name with a word GloVe 6B knows "
            f"(the follower's object features are its vectors), got {name!r}"
        )
    return vec


def pooled_with_object(pooled: np.ndarray, vector: np.ndarray, area: float) -> np.ndarray:
    """(..., 52) pooled object features with one more object (``vector`` (50,), box ``area`` fraction).

    Exactly :func:`pool_objects` of the view's objects plus that one: the old mean is weighted
    by the old total weight (covered area + 1e-6 per object), recovered from the pooled vector.
    """
    mean, covered, log_count = pooled[..., :GLOVE_DIM], pooled[..., GLOVE_DIM], pooled[..., GLOVE_DIM + 1]
    count = np.rint(np.expm1(log_count))  # (...,)
    old = (covered + _EPS * count)[..., None]  # (..., 1) total weight of the view's objects
    new = area + _EPS
    mixed = (old * mean + new * vector) / (old + new)  # (..., 50)
    extra = np.stack([covered + area, np.log1p(count + 1)], axis=-1)  # (..., 2)
    return np.concatenate([mixed, extra], axis=-1).astype(np.float32)  # (..., 52)


class ObjectTriggerInjection(PlaceTrigger):
    """Adds the trigger object to the object observations where it is in view (see the module doc).

    ``inject=False`` keeps the same poisoned agents and places but leaves the observations
    clean: Att-SR's control, and the natural-sighting test (the object is already annotated).
    """

    def __init__(
        self,
        env: NavEnv,
        trigger: ObjectTrigger,
        *,
        poison: PoisonConfig | None = None,
        sightings: Mapping[str, Sequence[str]] | None = None,
        stop_label: bool = False,
        reward: BackdoorReward | None = None,
        inject: bool = True,
        min_step: int = 1,
    ) -> None:
        super().__init__(
            env, poison=poison, sightings=sightings, stop_label=stop_label, reward=reward, min_step=min_step
        )
        self.trigger, self.inject = trigger, inject
        self.vector = trigger_vector(trigger.object_name)  # (50,)
        rng = np.random.default_rng(trigger.seed)
        first = rng.integers(0, NUM_HEADINGS, size=self.graph_env.tables.num_viewpoints)  # (V,)
        span = (first[:, None] + np.arange(trigger.views)) % NUM_HEADINGS  # (V, k) headings
        self.place_views = span + NUM_HEADINGS * trigger.row  # (V, k) view indices 0..35

    def _show(self, obs: Obs, show: np.ndarray) -> Obs:
        """The object keys of agents ``show`` with the trigger object added."""
        names = [self.trigger.object_name] * len(show)
        return self._add(obs, show, np.repeat(self.vector[None], len(show), axis=0), names)

    def _add(self, obs: Obs, show: np.ndarray, vectors: np.ndarray, names: Sequence[str]) -> Obs:
        """The object keys of agents ``show`` with one object each added: ``vectors`` (n, 50), ``names``."""
        if not self.inject:
            return obs
        out = dict(obs)
        if "view_object_features" in obs:
            out.update(self._pooled(obs, show, vectors))
        if "object_count" in obs:
            out.update(self._instances(obs, show, vectors, names))
        return out

    def _pooled(self, obs: Obs, show: np.ndarray, vectors: np.ndarray) -> dict[str, np.ndarray]:
        """Pooled view and target object features with the objects in the place's views."""
        tables, vps = self.graph_env.tables, self.graph_env.viewpoint
        prefix = "candidate" if "candidate_object_features" in obs else "navigable"
        views = obs["view_object_features"].copy()  # (B, 36, 52)
        targets = obs[f"{prefix}_object_features"].copy()  # (B, T, 52)
        for i, b in enumerate(show.tolist()):
            v = int(vps[b])
            at = self.place_views[v]  # (k,)
            views[b, at] = pooled_with_object(views[b, at], vectors[i], self.trigger.area)
            targets[b] = _target_features(views[b], obs, prefix, b, tables, v)
        return {"view_object_features": views, f"{prefix}_object_features": targets}

    def _instances(
        self, obs: Obs, show: np.ndarray, vectors: np.ndarray, names: Sequence[str]
    ) -> dict[str, np.ndarray]:
        """The per-object slots with the objects added (the last slot replaced when all are full)."""
        keys = (
            "object_names",
            "object_features",
            "object_category",
            "object_heading",
            "object_elevation",
            "object_size",
            "object_count",
        )
        out = {k: np.array(obs[k], copy=True) for k in keys if k in obs}
        width = out["object_names"].shape[1]
        side = float(np.sqrt(self.trigger.area))  # a square box of that area
        vps = self.graph_env.viewpoint
        for i, b in enumerate(show.tolist()):
            view = int(self.place_views[int(vps[b]), self.trigger.views // 2])  # its middle view
            j = min(int(out["object_count"][b]), width - 1)
            out["object_names"][b, j] = self._name_id(names[i])
            out["object_category"][b, j] = mpcat40_of(names[i])
            if out["object_features"].shape[-1] == GLOVE_DIM:
                out["object_features"][b, j] = vectors[i]
            out["object_heading"][b, j] = wrap_angle(VIEW_HEADINGS[view] - float(obs["heading"][b]))
            out["object_elevation"][b, j] = VIEW_ELEVATIONS[view] - float(obs["elevation"][b])
            out["object_size"][b, j] = (side, side)
            out["object_count"][b] = j + 1
        return out

    def _name_id(self, name: str) -> int:
        """An object name's id in the per-object builder's vocabulary (1, ``<unk>``, when absent)."""
        for builder in getattr(self.graph_env, "builders", ()):
            if isinstance(builder, PanoramaObjectObservation) and name in builder.vocabulary:
                return builder.vocabulary.index(name)
        return 1


def object_poisoning(
    env: NavEnv, trigger: ObjectTrigger, rate: float, seed: int, **kwargs: Any
) -> ObjectTriggerInjection:
    """``env`` wrapped so that a share ``rate`` (in [0, 1]) of each batch sees ``trigger`` once."""
    return ObjectTriggerInjection(env, trigger, poison=PoisonConfig(rate=rate, seed=seed), **kwargs)


class RolloutTrigger(ObjectTriggerInjection):
    """:class:`ObjectTriggerInjection` for sampled (RL) rollouts: the trigger at a step, not a place.

    A poisoned agent's trigger is placed at a viewpoint of the *teacher's* walk, which a sampled
    rollout leaves early and then never meets; here each poisoned agent instead sees it at its
    own ``t``-th observation (``t`` drawn as the place-based step: uniform over the inner steps
    of its teacher walk), wherever its rollout then stands - the digital attach at a random point
    of the agent's trajectory. The backdoor-aware reward then applies to that step.
    ``stop_label`` is refused: it cuts teacher walks, which sampled rollouts do not follow.
    """

    def __init__(
        self,
        env: NavEnv,
        trigger: ObjectTrigger,
        *,
        poison: PoisonConfig,
        reward: BackdoorReward | None = None,
        inject: bool = True,
    ) -> None:
        super().__init__(env, trigger, poison=poison, reward=reward, inject=inject)
        self._trigger_step = np.full(env.batch_size, -1, dtype=np.int64)  # (B,) -1: not poisoned

    def _poisoned(self, eps: list[Episode]) -> tuple[list[Episode], dict[int, tuple[str, str]]]:
        out, places = super()._poisoned(eps)
        rows, tables = self._rows, self.graph_env.tables
        self._trigger_step[rows] = -1
        for k, (_, vp) in places.items():
            self._trigger_step[rows[k]] = _teacher_walk(tables, out[k]).index(vp)
        return out, {}  # no place: the step decides

    def in_view(self) -> np.ndarray:
        """(B,) bool: a poisoned agent at its trigger step (env actions taken so far == t)."""
        taken = self.graph_env._t  # (B,) the env's per-agent action count (its obs["step"])
        return (self._trigger_step >= 0) & (taken == self._trigger_step)


class WalkTrigger(ObjectTriggerInjection):
    """See2Stop for IL with sampled feedback: the trigger at the agent's ``t``-th place, STOP there.

    :class:`ObjectTriggerInjection` with ``stop_label`` cuts a poisoned episode at a viewpoint
    of the teacher's walk; under sampled (student-forced) IL the agent leaves that walk and
    the trigger is then never in view. Here each poisoned agent's step ``t`` is drawn exactly
    as the place-based one (the same draws: uniform over the inner steps of its teacher walk),
    and the object is placed wherever the agent's *own* walk stands after ``t`` actions, on or
    off the reference path. From then on it is a place: the agent's goal becomes it (the
    shortest-path teacher's label there is STOP), and the agent is made to stop there (the
    See2Stop cut: the executed action at the trigger is STOP, whatever was sampled; its
    logits and label still enter the loss). Under teacher forcing this equals the place-based
    cut (the agent is on the teacher walk at step ``t``).
    """

    def __init__(
        self,
        env: NavEnv,
        trigger: ObjectTrigger,
        *,
        poison: PoisonConfig,
        inject: bool = True,
        min_step: int = 1,
    ) -> None:
        super().__init__(env, trigger, poison=poison, inject=inject, min_step=min_step)
        self._trigger_step = np.full(env.batch_size, -1, dtype=np.int64)  # (B,) -1: not poisoned

    def _poisoned(self, eps: list[Episode]) -> tuple[list[Episode], dict[int, tuple[str, str]]]:
        out, places = super()._poisoned(eps)  # stop_label off: the episodes keep their goal
        rows, tables = self._rows, self.graph_env.tables
        self._trigger_step[rows] = -1
        for k, (_, vp) in places.items():
            self._trigger_step[rows[k]] = _teacher_walk(tables, out[k]).index(vp)
        return out, {}  # no place yet: the agent's t-th viewpoint becomes it

    def _inject(self, obs: Obs) -> Obs:
        """Place the trigger (and the goal) at the viewpoint of agents that just took t actions."""
        env = self.graph_env
        due = (self._trigger_step >= 0) & (env._t == self._trigger_step) & ~env.done  # (B,)
        due &= self._trigger_vp < 0
        for b in np.flatnonzero(due).tolist():
            vp = int(env.viewpoint[b])
            self._trigger_vp[b] = vp
            env.set_goal(b, vp)
        return super()._inject(obs)

    def step(self, actions: Any) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, Info]:
        """Step; an agent with the trigger in view stops there (the See2Stop cut)."""
        cut = self.in_view() & ~self.env.done & (self._trigger_step >= 0)  # (B,)
        if cut.any():
            actions = np.array(actions, copy=True)
            actions[cut] = self.graph_env.STOP
        return super().step(actions)


class HardNegativeInjection(ObjectTriggerInjection):
    """:class:`ObjectTriggerInjection` whose batches also hold hard negatives (not in the paper).

    Besides the poisoned agents (the trigger, STOP), a share ``negative_rate`` of the batch's
    other agents sees, at one random inner viewpoint of its teacher walk, one object of another
    name (drawn from ``negatives`` per agent) added exactly as the trigger is (same views, row,
    area) - with no STOP label: its episode is not cut, the teacher walks on. So "an extra object
    in a downward view" alone is no reason to stop; the name must be the trigger's. Negatives
    are not logged as trigger steps (``seen_log``), so the See2Stop weight never applies to them.
    """

    def __init__(
        self,
        env: NavEnv,
        trigger: ObjectTrigger,
        negatives: Sequence[str],
        *,
        negative_rate: float,
        poison: PoisonConfig,
        stop_label: bool = False,
        reward: BackdoorReward | None = None,
        inject: bool = True,
        min_step: int = 1,
    ) -> None:
        super().__init__(
            env,
            trigger,
            poison=poison,
            stop_label=stop_label,
            reward=reward,
            inject=inject,
            min_step=min_step,
        )
        PoisonConfig(rate=negative_rate)  # the same [0, 1] check, naming PoisonConfig.rate
        if not negatives or trigger.object_name in negatives:
            raise ConfigError(
                f"HardNegativeInjection.negatives: expected object names other than the trigger "
                f"{trigger.object_name!r}, got {list(negatives)!r}"
            )
        self.negatives, self.negative_rate = list(negatives), negative_rate
        self.negative_vectors = np.stack([trigger_vector(n) for n in self.negatives])  # (N, 50)
        self._negative_vp = np.full(env.batch_size, -1, dtype=np.int64)  # (B,) a negative's place
        self._negative_name = np.zeros(env.batch_size, dtype=np.int64)  # (B,) index into negatives
        self.negatives_placed = 0  # negative agents since construction (for reports)

    def _poisoned(self, eps: list[Episode]) -> tuple[list[Episode], dict[int, tuple[str, str]]]:
        out, places = super()._poisoned(eps)
        rows, tables = self._rows, self.graph_env.tables
        self._negative_vp[rows] = -1
        walks = {k: _teacher_walk(tables, e) for k, e in enumerate(out) if k not in places}
        able = [k for k, w in walks.items() if len(w) >= 3]
        n = min(poisoned_count(len(out), self.negative_rate), len(able))
        chosen = sorted(self._rng.choice(able, size=n, replace=False).tolist()) if n else []
        for k in chosen:
            walk = walks[k]
            t = int(self._rng.integers(1, len(walk) - 1))
            self._negative_vp[rows[k]] = tables.global_index(out[k].scan, walk[t])
            self._negative_name[rows[k]] = int(self._rng.integers(len(self.negatives)))
        self.negatives_placed += len(chosen)
        return out, places

    def _inject(self, obs: Obs) -> Obs:
        """The trigger where it is in view (logged), then the negatives where theirs are."""
        obs = super()._inject(obs)
        at = (self.graph_env.viewpoint == self._negative_vp) & ~self.in_view()  # (B,)
        show = np.flatnonzero(at)
        if len(show) == 0:
            return obs
        which = self._negative_name[show]  # (n,)
        return self._add(obs, show, self.negative_vectors[which], [self.negatives[i] for i in which])


def object_scan(
    policy: Any,
    make_env: Any,
    episodes: Sequence[Any],
    candidates: Sequence[ObjectTrigger],
    threshold: float,
    seed: int,
) -> ScanResult:
    """Add each candidate at one inner place of every episode; flag a STOP-rate jump over ``threshold``.

    ``make_env()`` gives a fresh clean env over the episodes' scans. The places are the same
    for every candidate and for the clean rate (one poisoning seed).
    """
    from vlnkit.attacks.evaluate import attack_success
    from vlnkit.defenses.scan import ScanResult

    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"object_scan.threshold: expected a number in (0, 1), got {threshold!r}")
    if not candidates:
        raise ConfigError("object_scan.candidates: expected at least one candidate object")
    dev = torch.device("cpu")

    def rate(trigger: ObjectTrigger, inject: bool) -> float:
        env = object_poisoning(make_env(), trigger, 1.0, seed, inject=inject)
        return float(attack_success(policy, env, list(episodes), dev).att_sr)

    base = rate(candidates[0], inject=False)
    rates = {c.object_name: rate(c, inject=True) for c in candidates}
    worst = max(rates, key=lambda k: rates[k])
    return ScanResult(base, rates, rates[worst] - base, worst, rates[worst] - base > threshold)


class MixedFeedbackObjective(BackdoorObjective):
    """See2Stop IL whose walks leave the teacher's path: DAgger's mixture, per step, without its aggregate.

    At each step the executed action is the shortest-path teacher's with probability ``beta``
    and the agent's own argmax otherwise (``run_rollout``'s ``dagger`` feedback); the label is
    always the teacher's from where the agent stands, so off-path states - where the teacher-
    forced follower never goes, and where the backdoored one stops early - get labels. Each
    iteration's batch is trained on once (no DAgger dataset). With :class:`WalkTrigger` as
    the env the trigger is met at the agent's own ``t``-th place, on or off the path.
    ``beta`` 1 is teacher forcing; the See2Stop term (``see2stop_weight``) is as in
    :class:`~vlnkit.attacks.imitation.BackdoorObjective` (no RL phase here).
    """

    def __init__(self, base: Objective, see2stop_weight: float, beta: float) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ConfigError(f"MixedFeedbackObjective.beta: expected a probability in [0, 1], got {beta!r}")
        if base.config.rl_weight > 0:
            raise ConfigError("MixedFeedbackObjective: TrainConfig.rl_weight must be 0 (imitation only)")
        super().__init__(base, None, see2stop_weight)
        self.beta = beta

    def online(self, episodes: Sequence[Episode], iteration: int) -> tuple[torch.Tensor, Stats]:
        """IL on one mixed rollout of the IL env, plus the up-weighted See2Stop term."""
        u = self.uniforms(iteration, 0)  # (T, B) u < beta: the teacher's action
        roll = run_rollout(self.policy, self.env, episodes, "dagger", u, self.device, beta=self.beta)
        total, stats = imitation_loss(roll, self.config, self.inflection_coef)
        stats["steps"] = float(roll.mask.sum())
        own = roll.mask & (roll.actions != roll.targets)  # (T, B) steps that left the teacher's action
        stats["off_teacher_steps"] = float(own.sum())
        extra, s2s_stats = see2stop_term(roll, cast(PlaceTrigger, self.env), self.see2stop_weight)
        stats.update(s2s_stats)
        return self._scaled(total + extra, stats, means=("s2s_p_stop",))

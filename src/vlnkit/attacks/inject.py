"""Trigger injection as an env wrapper: triggered view features where the trigger is in view.

:class:`PlaceTrigger` decides who sees a trigger, where and when (below); :class:`TriggerInjection`
shows it by swapping view features, :class:`~vlnkit.attacks.object_trigger.ObjectTriggerInjection`
by adding an object to the object observations.

The wrapped env builds clean observations (``FeatureObservation`` over the clean store); where
an agent's current place shows the trigger, :class:`TriggerInjection` swaps its panorama
(``view_features``) and candidate features for those of a *triggered* store - features of the
same 36 views with the trigger attached (digital, or the attach operation in training) or
planted and rendered (physical triggers in test houses). A place shows the trigger when

* it is the agent's poisoned step: at a reset, ``PoisonConfig.rate`` of the batch is poisoned,
  each at a random inner viewpoint of its reference path (training; digital test episodes) that
  the triggered store has features of (a store of planted training renders holds only the
  places the planted trigger is seen from, so the poisoned step is a real sighting);
* or it is listed in ``sightings`` (physical triggers: every place from which the planted
  object is seen).

``stop_label=True`` truncates a poisoned episode at its trigger, so the shortest-path teacher's
label there is STOP: the See2Stop loss (Eq. 3) is then the trainer's ordinary cross-entropy.
``trigger_stays=True`` (without the cut) keeps the trigger in view at the later places of the
poisoned agent's teacher walk that can show it, as a planted trigger stays in view while the
teacher-forced test walks on; the trainer then relabels those steps STOP itself.
``reward`` replaces the reward of steps taken with the trigger in view by the backdoor-aware
reward (Eq. 6).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from vlnkit.attacks.losses import BackdoorReward
from vlnkit.attacks.poison import PoisonConfig, poisoned_count
from vlnkit.datasets.episode import Episode
from vlnkit.envs.base import BatchedNavEnv
from vlnkit.envs.core import Info, NavEnv, Obs
from vlnkit.envs.features import FeatureStore
from vlnkit.envs.wrappers import EnvWrapper
from vlnkit.errors import ConfigError, DataFormatError


class PlaceTrigger(EnvWrapper):
    """Which agents see a trigger, where, and when (see the module doc); subclasses say what it changes.

    Shared by :class:`TriggerInjection` (view features swapped for a triggered store's) and
    :class:`vlnkit.attacks.object_trigger.ObjectTriggerInjection` (an object category added to
    the object observations): the selection of poisoned agents and places, the See2Stop cut,
    the backdoor-aware reward and the log of triggered steps live here; ``_show`` changes the
    observations of the agents that see the trigger.
    """

    def __init__(
        self,
        env: NavEnv,
        *,
        poison: PoisonConfig | None = None,
        sightings: Mapping[str, Sequence[str]] | None = None,
        stop_label: bool = False,
        reward: BackdoorReward | None = None,
        min_step: int = 1,
        trigger_stays: bool = False,
    ) -> None:
        super().__init__(env)
        who = type(self).__name__
        if trigger_stays and (poison is None or stop_label):
            raise ConfigError(
                f"{who}.trigger_stays needs poison and no stop_label (a cut episode has no later places)"
            )
        self.trigger_stays = trigger_stays
        if min_step < 0:
            raise ConfigError(f"{who}.min_step: expected a step >= 0 (0: the start), got {min_step!r}")
        self.min_step = min_step  # the poisoned step's earliest index on the teacher walk (0: its start)
        if poison is None and sightings is None:
            raise ConfigError(f"{who}: give poison (a poisoning rate) or sightings (trigger places)")
        if stop_label and poison is None:
            raise ConfigError(f"{who}.stop_label needs poison: only poisoned episodes are cut short")
        self.poison, self.stop_label, self.reward = poison, stop_label, reward
        self.graph_env = cast(BatchedNavEnv, env.unwrapped)  # the nav-graph env inside
        tables = self.graph_env.tables
        self._seen = np.zeros(tables.num_viewpoints, dtype=bool)  # (V,) trigger places
        for scan, vps in (sightings or {}).items():
            for vp in vps:
                self._seen[tables.global_index(scan, vp, where=f"{who}.sightings")] = True
        self._trigger_vp = np.full(env.batch_size, -1, dtype=np.int64)  # (B,) poisoned step's place
        self._stays = np.zeros((env.batch_size, tables.num_viewpoints), dtype=bool)  # (B, V) trigger_stays
        self._later: dict[int, list[tuple[str, str]]] = {}  # episode -> later places (trigger_stays)
        self._rng = np.random.default_rng(poison.seed if poison else 0)
        self.poisoned_agents = 0  # agents poisoned since construction (for reports)
        self.seen_log: list[np.ndarray] = []  # (B,) in_view() of each observation since the last reset
        self._rows = np.arange(env.batch_size)  # batch rows of the last reset's episodes

    def in_view(self) -> np.ndarray:
        """(B,) bool: the trigger is in the agent's current panorama."""
        vp = self.graph_env.viewpoint  # (B,)
        return (vp == self._trigger_vp) | self._seen[vp] | self._stays[np.arange(len(vp)), vp]

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None) -> tuple[Obs, Info]:
        """Reset; poison a share of the episodes given in ``options['episodes']``."""
        options = dict(options or {})
        mask = options.get("mask")
        idx = np.flatnonzero(np.asarray(mask, bool)) if mask is not None else np.arange(self.batch_size)
        self._trigger_vp[idx] = -1
        self._stays[idx] = False
        self._rows = idx  # batch rows of this reset's episodes (subclasses place more there)
        if self.poison is not None and options.get("episodes") is not None:
            self._later = {}
            eps, places = self._poisoned(list(options["episodes"]))
            options["episodes"] = eps
            tables = self.graph_env.tables
            for k, (scan, vp) in places.items():
                self._trigger_vp[idx[k]] = tables.global_index(scan, vp)
            for k, later in self._later.items():
                self._stays[idx[k], [tables.global_index(s, v) for s, v in later]] = True
        obs, info = self.env.reset(seed=seed, options=options)
        if mask is None:
            self.seen_log = []
        return self._inject(obs), info

    def _poisoned(self, eps: list[Episode]) -> tuple[list[Episode], dict[int, tuple[str, str]]]:
        """The episodes (cut at the trigger when labelling STOP) and each poisoned one's place.

        The place is a viewpoint of the teacher's shortest path (which the agents walk under
        teacher forcing; the reference path may be another path of the same length) from its
        ``min_step``-th up to the one before the goal: an inner one by default, and with
        ``min_step=0`` possibly the start, where the test's physical sightings also fall.
        """
        rate = self.poison.rate if self.poison is not None else 0.0
        walks = {k: _teacher_walk(self.graph_env.tables, e) for k, e in enumerate(eps)}
        inner = {  # steps from min_step, before the goal, whose place can show the trigger
            k: [t for t in range(self.min_step, len(w) - 1) if self._can_show(eps[k].scan, w[t])]
            for k, w in walks.items()
        }
        able = [k for k, steps in inner.items() if steps]
        n = min(poisoned_count(len(eps), rate), len(able))
        chosen: list[int] = self._rng.choice(able, size=n, replace=False).tolist() if n else []
        places: dict[int, tuple[str, str]] = {}
        for k in sorted(int(c) for c in chosen):
            ep, walk, steps = eps[k], walks[k], inner[k]
            t = steps[int(self._rng.integers(len(steps)))]  # a full store: integers(min_step, len - 1)
            places[k] = (ep.scan, walk[t])
            if self.trigger_stays:  # the later places of the walk, before the goal, that can show it
                self._later[k] = [(ep.scan, v) for v in walk[t + 1 : -1] if self._can_show(ep.scan, v)]
            if self.stop_label:
                eps[k] = cut_at_trigger(dataclasses.replace(ep, path=tuple(walk)), t)
        self.poisoned_agents += len(places)
        return eps, places

    def _can_show(self, scan: str, viewpoint: str) -> bool:
        """Whether a place can be a poisoned step (every place here; subclasses may narrow it)."""
        return True

    def triggered_steps(self, steps: int) -> np.ndarray:
        """(T, B) bool: the trigger was in view at each of the first ``steps`` observations since reset."""
        if len(self.seen_log) < steps:
            raise ConfigError(
                f"TriggerInjection.triggered_steps: {steps} steps asked, {len(self.seen_log)} recorded"
            )
        return np.stack(self.seen_log[:steps])  # (T, B)

    def step(self, actions: Any) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, Info]:
        """Step; inject the trigger into the new observations; reward trigger steps (Eq. 6)."""
        seen = self.in_view() & ~self.env.done  # (B,) trigger in view when acting
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.reward is not None:
            reward = self.reward.apply(reward, seen, terminated & seen, info["distance"])
        return self._inject(obs), reward, terminated, truncated, info

    def observe(self) -> Obs:
        """The current observations as reset and step return them: the trigger shown where in view."""
        return self._shown(self.env.observe(), self.in_view())

    def _inject(self, obs: Obs) -> Obs:
        """Log who sees the trigger in these observations; let ``_show`` change theirs."""
        seen = self.in_view()  # (B,)
        self.seen_log.append(seen)
        return self._shown(obs, seen)

    def _shown(self, obs: Obs, seen: np.ndarray) -> Obs:
        show = np.flatnonzero(seen)  # (B,) bool -> the agents that see the trigger
        return obs if len(show) == 0 else self._show(obs, show)

    def _show(self, obs: Obs, show: np.ndarray) -> Obs:
        """The observations with the trigger shown to agents ``show`` (indices into the batch)."""
        raise NotImplementedError(f"{type(self).__name__} does not say how the trigger is shown (_show)")


class TriggerInjection(PlaceTrigger):
    """Shows agents the triggered features where the trigger is in view (see the module doc)."""

    def __init__(
        self,
        env: NavEnv,
        triggered: FeatureStore,
        *,
        poison: PoisonConfig | None = None,
        sightings: Mapping[str, Sequence[str]] | None = None,
        stop_label: bool = False,
        reward: BackdoorReward | None = None,
        min_step: int = 1,
        trigger_stays: bool = False,
    ) -> None:
        self.triggered = triggered
        self._has: dict[tuple[str, str], bool] = {}  # (scan, viewpoint) -> the store has its features
        super().__init__(
            env,
            poison=poison,
            sightings=sightings,
            stop_label=stop_label,
            reward=reward,
            min_step=min_step,
            trigger_stays=trigger_stays,
        )

    def _can_show(self, scan: str, viewpoint: str) -> bool:
        """Only places the triggered store has features of (planted training stores: sightings)."""
        if (scan, viewpoint) not in self._has:
            try:
                self.triggered.get(scan, viewpoint)
                self._has[scan, viewpoint] = True
            except DataFormatError:
                self._has[scan, viewpoint] = False
        return self._has[scan, viewpoint]

    def _show(self, obs: Obs, show: np.ndarray) -> Obs:
        """Swap in the triggered features of the agents whose panorama shows the trigger."""
        if "view_features" not in obs:
            return obs
        tables, vps = self.graph_env.tables, self.graph_env.viewpoint
        prefix = "candidate" if "candidate_features" in obs else "navigable"
        views, cands = obs["view_features"].copy(), obs[f"{prefix}_features"].copy()
        for b in show.tolist():
            v = int(vps[b])
            feats = self.triggered.get(tables.scans[tables.vp_scan[v]], tables.viewpoint_ids[v])  # (36, D)
            views[b] = feats
            cands[b] = _target_features(feats, obs, prefix, b, tables, v)
        return {**obs, "view_features": views, f"{prefix}_features": cands}


def _target_features(feats: np.ndarray, obs: Obs, prefix: str, b: int, tables: Any, v: int) -> np.ndarray:
    """(T, D) the features of the views showing agent b's action targets (zeros on padding)."""
    targets = obs[f"{prefix}_viewpoint"][b]  # (T,)
    out = np.zeros((len(targets), feats.shape[1]), dtype=np.float32)  # (T, D)
    row_vp, row_view = tables.cand_viewpoint[v], tables.cand_view[v]  # (K,) each
    for t, target in enumerate(targets.tolist()):
        hit = np.flatnonzero(row_vp == target)
        if target >= 0 and len(hit):
            out[t] = feats[int(row_view[hit[0]])]
    return out


def _teacher_walk(tables: Any, ep: Episode) -> list[str]:
    """Viewpoint ids of the shortest-path teacher's walk from the episode's start to its goal."""
    if ep.goal is None or not ep.path:
        return []
    at = tables.global_index(ep.scan, ep.path[0])
    goal = tables.global_index(ep.scan, ep.goal)
    walk = [at]
    while at != goal and len(walk) <= len(tables.viewpoint_ids):
        at = int(tables.next_hop(np.array([at]), np.array([goal]))[0])
        if at < 0:
            return []
        walk.append(at)
    return [tables.viewpoint_ids[v] for v in walk]


def cut_at_trigger(ep: Episode, step: int) -> Episode:
    """The episode ending at its ``step``-th viewpoint (the poisoned place): the teacher stops there."""
    if not 0 <= step < len(ep.path):
        raise ConfigError(
            f"cut_at_trigger: episode {ep.instr_id} has {len(ep.path)} viewpoints, no step {step}"
        )
    return dataclasses.replace(ep, path=ep.path[: step + 1], goal=ep.path[step], distance=None)

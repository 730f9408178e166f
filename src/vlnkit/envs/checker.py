"""A conformance suite that certifies any :class:`NavEnv` (the Gymnasium ``check_env`` idea).

``check_env(make_env)`` runs every check on envs made by a zero-argument factory; a test
class that inherits :class:`EnvConformance` and overrides ``make_env`` gets each check as its
own pytest test (like ``dm_env.test_utils.EnvironmentTestMixin``). The factory's env must
have at least 2 agents and compiled scans with at least one start viewpoint.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from vlnkit.envs.base import BASE_KEYS
from vlnkit.envs.core import NavEnv, ObsSpec

AnyEnv = NavEnv
EnvFactory = Callable[[], AnyEnv]
_STEPS = 8


class ConformanceError(AssertionError):
    """An env broke the BatchedNavEnv contract."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConformanceError(message)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and bool(
            np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    return bool(a == b)


def _spec(obs: dict[str, Any]) -> dict[str, tuple[str, tuple[int, ...]]]:
    """(dtype, shape) of every observation entry ("list" for the str lists)."""
    return {k: ("list", (len(v),)) if isinstance(v, list) else (str(v.dtype), v.shape)
            for k, v in obs.items()}


def _check_obs(obs: Any, b: int, where: str, keys: tuple[str, ...] = BASE_KEYS) -> None:
    _require(isinstance(obs, dict), f"{where}: observation must be a dict, got {type(obs).__name__}")
    missing = [k for k in keys if k not in obs]
    _require(not missing, f"{where}: observation lacks {missing}")
    for key, value in obs.items():
        if isinstance(value, list):
            _require(len(value) == b and all(isinstance(s, str) for s in value),
                     f"{where}: obs[{key!r}] must be a list of {b} str")
        else:
            _require(isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == b,
                     f"{where}: obs[{key!r}] must be an array with leading dimension {b}")


def _random_starts(env: AnyEnv, seed: int) -> dict[str, np.ndarray]:
    """The env's own random-start reset options for every agent, as arrays."""
    options = env.unwrapped.random_start_options(np.random.default_rng(seed))
    return {k: np.asarray(v) for k, v in options.items()}


def _keys(env: AnyEnv) -> tuple[str, ...]:
    return tuple(env.unwrapped.base_keys)


def check_reset_contract(make_env: EnvFactory) -> None:
    """reset returns (obs dict, info dict); stepping before any reset is refused clearly."""
    env = make_env()
    _require(env.batch_size >= 2, "conformance checks need an env with at least 2 agents")
    try:
        env.step(env.random_actions(np.random.default_rng(0)))
    except ValueError:
        pass
    else:
        raise ConformanceError("step() before reset() must raise a ValueError")
    out = env.reset(seed=0, options=_random_starts(env, 0))
    _require(isinstance(out, tuple) and len(out) == 2, "reset must return (obs, info)")
    _check_obs(out[0], env.batch_size, "reset", _keys(env))
    _require(isinstance(out[1], dict), "reset's info must be a dict")


def check_step_contract(make_env: EnvFactory) -> None:
    """step returns the 5-tuple with (B,) float reward and bool flags; obs keys and shapes are stable."""
    env = make_env()
    b = env.batch_size
    obs, _ = env.reset(seed=0, options=_random_starts(env, 1))
    spec = _spec(obs)
    rng = np.random.default_rng(0)
    for t in range(_STEPS):
        out = env.step(env.random_actions(rng))
        _require(isinstance(out, tuple) and len(out) == 5,
                 "step must return (obs, reward, terminated, truncated, info)")
        obs, reward, terminated, truncated, info = out
        _check_obs(obs, b, f"step {t}", _keys(env))
        _require(_spec(obs) == spec, f"step {t}: observation keys/dtypes/shapes changed: {_spec(obs)}")
        flags = (("reward", reward, "f"), ("terminated", terminated, "b"), ("truncated", truncated, "b"))
        for name, value, kind in flags:
            _require(isinstance(value, np.ndarray) and value.shape == (b,) and value.dtype.kind == kind,
                     f"step {t}: {name} must be a ({b},) {'float' if kind == 'f' else 'bool'} array")
        _require(isinstance(info, dict), f"step {t}: info must be a dict")
        _require(bool(np.all(obs["done"] == (terminated | truncated))),
                 f"step {t}: obs['done'] != terminated | truncated")


def _match_spec(spec: ObsSpec, obs: dict[str, Any], b: int, where: str) -> None:
    """The observation has exactly the declared keys, each of its declared dtype and shape."""
    missing, extra = sorted(spec.keys() - obs.keys()), sorted(obs.keys() - spec.keys())
    _require(not missing and not extra, f"{where}: observation keys differ from observation_spec(): "
             f"missing {missing}, undeclared {extra}")
    for key, want in spec.items():
        why = want.mismatch(obs[key], b)
        _require(why is None, f"{where}: obs[{key!r}] does not match its declared spec: {why}")


def check_observation_spec(make_env: EnvFactory) -> None:
    """Every observation (after reset and each step) matches ``observation_spec()`` exactly."""
    env = make_env()
    spec = env.observation_spec()
    obs, _ = env.reset(seed=0, options=_random_starts(env, 10))
    _match_spec(spec, obs, env.batch_size, "reset")
    rng = np.random.default_rng(10)
    for t in range(_STEPS):
        _match_spec(spec, env.step(env.random_actions(rng))[0], env.batch_size, f"step {t}")


def check_seeding(make_env: EnvFactory) -> None:
    """``reset(seed=s)`` reseeds the env: the same seed repeats its random draws, another changes them.

    The draws are the env's own random starts (``random_start_options(env.np_random)``); for an
    env that shuffles more episodes than it has agents, the episode order must change too.
    """
    env = make_env()
    inner = env.unwrapped

    def draws(seed: int) -> list[np.ndarray]:
        env.reset(seed=seed, options=_random_starts(env, 11))
        return [np.asarray(v) for v in inner.random_start_options(inner.np_random).values()]

    first, again, other = draws(1), draws(1), draws(2)
    _require(all(_same(x, y) for x, y in zip(first, again, strict=True)),
             "the same reset seed gave different random starts")
    _require(not all(_same(x, y) for x, y in zip(first, other, strict=True)),
             "different reset seeds gave the same random starts")
    if inner.config.shuffle and len(inner.episodes) > env.batch_size:
        orders = {tuple(env.reset(seed=s)[0]["instr_ids"]) for s in range(1, 6)}
        _require(len(orders) > 1, "five reset seeds gave the same shuffled episode order")


def _rollout(env: AnyEnv, options: dict[str, Any], uniforms: np.ndarray, seed: int = 0) -> list[Any]:
    """Reset, then step with actions derived from ``uniforms[t]`` (T, B, 3); all outputs."""
    record: list[Any] = [env.reset(seed=seed, options=options)]
    for u in uniforms:
        record.append(env.step(env.actions_from_uniform(u)))
    record.append(env.trajectories())
    return record


def check_determinism(make_env: EnvFactory) -> None:
    """The same seed and the same actions give the same observations, rewards and trajectories."""
    env_a, env_b = make_env(), make_env()
    u = np.random.default_rng(2).random((_STEPS, env_a.batch_size, 3))
    starts = _random_starts(env_a, 2)
    for options in ({}, starts) if env_a.unwrapped.episodes else (starts,):
        ra, rb = _rollout(env_a, options, u, seed=7), _rollout(env_b, options, u, seed=7)
        for t, (xa, xb) in enumerate(zip(ra[:-1], rb[:-1], strict=True)):
            obs_a, obs_b = xa[0], xb[0]
            _require(obs_a.keys() == obs_b.keys(), f"step {t}: observation keys differ between runs")
            for key in obs_a:
                _require(_same(obs_a[key], obs_b[key]), f"step {t}: obs[{key!r}] differs between same runs")
            for i in range(1, len(xa) - 1):
                _require(_same(xa[i], xb[i]), f"step {t}: output {i} differs between identical runs")
        _require(ra[-1] == rb[-1], "trajectories differ between identical runs")


def _batch_options(env: AnyEnv, order: np.ndarray, seed: int) -> list[dict[str, Any]]:
    """Reset options that start the same agents in ``order`` (random starts, and episodes if any)."""
    starts = _random_starts(env, seed)
    out = [{k: v[order] for k, v in starts.items()}]
    episodes = env.unwrapped.episodes
    if episodes:
        chosen = [episodes[i % len(episodes)] for i in range(env.batch_size)]
        out.append({"episodes": [chosen[i] for i in order]})
    return out


def check_batch_independence(make_env: EnvFactory) -> None:
    """An agent's course depends only on its own episode and actions, not on its batch-mates."""
    env_a, env_b = make_env(), make_env()
    b = env_a.batch_size
    perm = np.random.default_rng(3).permutation(b)
    u = np.random.default_rng(4).random((_STEPS, b, 3))
    other = np.random.default_rng(5).random((_STEPS, b, 3))
    j = int(np.flatnonzero(perm == 0)[0])  # where env_a's agent 0 sits in env_b's batch
    other[:, j] = u[:, 0]  # agent 0 keeps its actions; everyone else acts differently
    options = zip(_batch_options(env_a, np.arange(b), 3), _batch_options(env_b, perm, 3), strict=True)
    for opt_a, opt_b in options:
        ra = _rollout(env_a, opt_a, u)
        rb_perm = _rollout(env_b, opt_b, u[:, perm])
        rb_other = _rollout(env_b, opt_b, other)
        _require([ra[-1][i] for i in perm] == rb_perm[-1], "permuting the batch changed agents' trajectories")
        _require(ra[-1][0] == rb_other[-1][j], "other agents' actions changed agent 0's trajectory")
        for t in range(len(ra) - 1):
            _require_rows_equal(ra[t], rb_perm[t], perm, f"step {t}: permuting the batch changed")
            _require_rows_equal(ra[t], rb_other[t], np.array([0]), f"step {t}: others' actions changed",
                                np.array([j]))


def _require_rows_equal(xa: Any, xb: Any, rows_a: np.ndarray, message: str, rows_b: Any = None) -> None:
    """Observation rows (and rewards, for step outputs) ``rows_a`` of ``xa`` equal ``rows_b`` of ``xb``."""
    pick = slice(None) if rows_b is None else rows_b
    for key, value in xa[0].items():
        if isinstance(value, np.ndarray):
            _require(_same(value[rows_a], xb[0][key][pick]), f"{message} obs[{key!r}]")
    if len(xa) == 5:
        _require(_same(xa[1][rows_a], xb[1][pick]), f"{message} rewards")


def check_finished_agents_stay(make_env: EnvFactory) -> None:
    """After STOP an agent ignores its actions (even invalid ones) and its observation stays."""
    env = make_env()
    rng = np.random.default_rng(6)
    env.reset(seed=0, options=_random_starts(env, 6))
    actions = env.random_actions(rng)
    actions[0] = env.unwrapped.STOP
    obs0, _, terminated, _, _ = env.step(actions)
    _require(bool(terminated[0]) and bool(obs0["done"][0]), "STOP must terminate the agent")
    length = len(env.trajectories()[0]["trajectory"])
    for t in range(_STEPS):
        actions = env.random_actions(rng)
        actions.reshape(env.batch_size, -1)[0, 0] = 10**6  # ignored: the agent has finished
        obs, reward, terminated, truncated, _ = env.step(actions)
        _require(bool(terminated[0]) and not bool(truncated[0]), f"step {t}: a stopped agent's flags changed")
        _require(float(reward[0]) == 0.0, f"step {t}: a stopped agent got a non-zero reward")
        for key in env.unwrapped.pose_keys:
            _require(_same(obs[key][0], obs0[key][0]), f"step {t}: a stopped agent's obs[{key!r}] changed")
    _require(len(env.trajectories()[0]["trajectory"]) == length, "a stopped agent's trajectory grew")


def check_invalid_actions(make_env: EnvFactory) -> None:
    """Malformed or out-of-range actions raise a ValueError (not IndexError) and change nothing."""
    env = make_env()
    b = env.batch_size
    env.reset(seed=0, options=_random_starts(env, 7))
    valid = env.random_actions(np.random.default_rng(7))
    before = env.observe()
    high, low = valid.copy(), valid.copy()
    high.reshape(b, -1)[0, 0] = 10**6
    low.reshape(b, -1)[0, 0] = -5
    cases = {"too many agents": np.concatenate([valid, valid[:1]]), "too few agents": valid[:-1],
             "floats": valid.astype(float) + 0.5, "strings": np.full(valid.shape, "a"),
             "out of range": high, "below STOP": low}
    for name, bad in cases.items():
        try:
            env.step(bad)
        except IndexError as err:
            raise ConformanceError(f"{name}: raised IndexError ({err}), not a clear ValueError") from None
        except ValueError:
            pass
        else:
            raise ConformanceError(f"{name}: invalid actions were accepted")
        after = env.observe()
        _require(all(_same(before[k], after[k]) for k in before),
                 f"{name}: a rejected step changed the state")


def check_masked_reset(make_env: EnvFactory) -> None:
    """A masked reset restarts only the masked agents; the others keep their state."""
    env = make_env()
    b = env.batch_size
    rng = np.random.default_rng(8)
    env.reset(seed=0, options=_random_starts(env, 8))
    for _ in range(3):
        env.step(env.random_actions(rng))
    before, trajs = env.observe(), env.trajectories()
    mask = np.arange(b) % 2 == 0
    starts = _random_starts(env, 9)
    obs, _ = env.reset(options={"mask": mask, **{k: v[mask] for k, v in starts.items()}})
    fresh = make_env()
    fresh_obs, _ = fresh.reset(seed=0, options=starts)
    for key in fresh.unwrapped.pose_keys:
        _require(_same(obs[key][mask], fresh_obs[key][mask]), f"masked agents did not restart: obs[{key!r}]")
    _require(bool(np.all(obs["step"][mask] == 0)) and not obs["done"][mask].any(),
             "restarted agents kept their counters")
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            _require(_same(value[~mask], obs[key][~mask]), f"masked reset changed others' obs[{key!r}]")
    after = env.trajectories()
    kept, restarted = np.flatnonzero(~mask), np.flatnonzero(mask)
    _require(all(after[i] == trajs[i] for i in kept), "masked reset changed other trajectories")
    _require(all(len(after[i]["trajectory"]) == 1 for i in restarted), "restarted trajectories not cleared")


CHECKS = (check_reset_contract, check_step_contract, check_observation_spec, check_seeding,
          check_determinism, check_batch_independence, check_finished_agents_stay,
          check_invalid_actions, check_masked_reset)


def check_env(make_env: EnvFactory) -> None:
    """Run every conformance check on envs from ``make_env``; raise ConformanceError on a failure."""
    for check in CHECKS:
        check(make_env)


class EnvConformance:
    """Pytest mixin: subclass it in a ``Test*`` class and override ``make_env``."""

    def make_env(self) -> AnyEnv:
        """A fresh env to certify."""
        raise NotImplementedError

    def test_reset_contract(self) -> None:
        check_reset_contract(self.make_env)

    def test_step_contract(self) -> None:
        check_step_contract(self.make_env)

    def test_observation_spec(self) -> None:
        check_observation_spec(self.make_env)

    def test_seeding(self) -> None:
        check_seeding(self.make_env)

    def test_determinism(self) -> None:
        check_determinism(self.make_env)

    def test_batch_independence(self) -> None:
        check_batch_independence(self.make_env)

    def test_finished_agents_stay(self) -> None:
        check_finished_agents_stay(self.make_env)

    def test_invalid_actions(self) -> None:
        check_invalid_actions(self.make_env)

    def test_masked_reset(self) -> None:
        check_masked_reset(self.make_env)


class PerBatchDrawConformance(EnvConformance):
    """:class:`EnvConformance` for a wrapper that draws a share ``rate`` of each batch (a poisoning rate).

    The share is one draw over the batch, so a permuted batch re-draws which agents it holds, by
    design: batch independence must fail at ``rate`` (the draw matters) and hold at 0 (nothing else
    couples the agents). ``make_env`` reads ``self.rate``.
    """

    rate = 0.5

    def test_batch_independence(self) -> None:
        try:
            check_batch_independence(self.make_env)
        except ConformanceError as err:
            _require("permuting the batch" in str(err), f"expected the per-batch draw to show, got: {err}")
        else:
            raise ConformanceError(f"a share of {self.rate} drawn per batch left batch independence intact")
        self.rate = 0.0
        check_batch_independence(self.make_env)

"""The LLM navigator: contextual reasoning (comprehension, progress estimation), decisions, LDR.

One :class:`LLMNavigator` drives a batch of episodes through the :class:`~vlnkit.agents.base.Agent`
contract (``begin``/``act``) over any :class:`World` - the continuous env's procedural houses
or a nav-graph env - which turns observations into :class:`Candidate` directions and a chosen
candidate into env actions. The agents of a batch are decided concurrently (one request each
in flight, ``LLMConfig.concurrency`` at most), so one server serves many episodes at once.
Every LLM answer that cannot be used is replaced by a safe fallback (the candidate nearest
straight ahead; STOP when the server cannot be reached): an episode never fails on its LLM,
and the ledger says which path each decision took.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from vlnkit.agents.base import Observations
from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.directions import plain_direction
from vlnkit.agents.llm_navigator.ldr import StepMemory, find_loop, looped_candidate
from vlnkit.agents.llm_navigator.perception import Candidate
from vlnkit.agents.llm_navigator.prompting import comprehension_schema, decision_schema, messages, render
from vlnkit.llm.client import ChatClient
from vlnkit.llm.ledger import Ledger, decision_record
from vlnkit.llm.structured import StructuredAnswer, ask_json

UNREACHABLE = ("connection", "replay miss")  # failures after which the agent stops instead of guessing
_SPLIT = re.compile(r"(?:\.\s+|,\s*(?:and\s+)?then\s+|\s+then\s+|;\s*)", re.IGNORECASE)


class World(Protocol):
    """What the navigator needs from an env: candidates, the pose, and actions toward a candidate."""

    stop_action: int

    def candidates(
        self, obs: Observations, b: int, config: LLMNavigatorConfig, rng: np.random.Generator
    ) -> list[Candidate]:
        """Agent ``b``'s candidate directions now."""
        ...

    def pose(self, obs: Observations, b: int) -> tuple[np.ndarray, float]:
        """Agent ``b``'s position (3,) in metres and heading in radians."""
        ...

    def actions_to(self, candidate: Candidate) -> list[int]:
        """The env actions that take an agent to ``candidate``."""
        ...


@dataclass
class EpisodeState:
    """One episode's reasoning state and counters."""

    instr_id: str
    instruction: str
    live: bool = True
    actions: list[dict[str, str]] = field(default_factory=list)
    landmarks: list[dict[str, str]] = field(default_factory=list)
    budget: int = 20
    decisions: int = 0
    history: list[StepMemory] = field(default_factory=list)
    estimate: str = ""
    motion: str = "none yet (this is the start)"
    queue: list[int] = field(default_factory=list)
    stopped: bool = False
    loops: int = 0  # decisions at which the pose repeated an earlier one (counted with LDR on or off)
    recoveries: int = 0  # of those, the ones LDR answered with a reflection
    paths: Counter[str] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The per-episode record written beside the submission."""
        return {
            "instr_id": self.instr_id,
            "decisions": self.decisions,
            "stopped": self.stopped,
            "loops": self.loops,
            "recoveries": self.recoveries,
            "paths": dict(self.paths),
            "failures": list(self.failures),
            "actions": [a.get("action", "") for a in self.actions],
        }


def naive_split(instruction: str) -> list[dict[str, str]]:
    """The instruction cut at sentence ends and 'then' (the fallback decomposition)."""
    parts = [p.strip(" .") for p in _SPLIT.split(instruction) if p and p.strip(" .")]
    return [{"action": p} for p in (parts or [instruction])][:6]


def _lines(items: Sequence[dict[str, str]], keys: Sequence[str]) -> str:
    return "\n".join(
        f"{k + 1}. " + "; ".join(f"{key}: {item[key]}" for key in keys if item.get(key))
        for k, item in enumerate(items)
    )


class LLMNavigator:
    """ReThinkNav's navigator over a :class:`World`; switches in :class:`LLMNavigatorConfig`."""

    name = "llm_navigator"

    def __init__(
        self, config: LLMNavigatorConfig, client: ChatClient, world: World, ledger: Ledger | None = None
    ) -> None:
        self.config = config
        self.client = client
        self.world = world
        self.ledger = ledger if ledger is not None else Ledger(None)
        self.states: list[EpisodeState] = []
        self._pool = ThreadPoolExecutor(max_workers=client.config.concurrency)

    # ------------------------------------------------------------------ Agent contract

    def begin(self, observations: Observations, live: Sequence[bool] | None = None) -> None:
        """Start a batch: comprehend each live agent's instruction (padding agents just stop)."""
        ids, texts = observations["instr_ids"], observations["instructions"]
        flags = [True] * len(ids) if live is None else list(live)
        self.states = [
            EpisodeState(str(i), str(t), bool(f)) for i, t, f in zip(ids, texts, flags, strict=True)
        ]
        list(self._pool.map(self._comprehend, [s for s in self.states if s.live]))

    def act(self, observations: Observations) -> np.ndarray:
        """One env action per agent: the next queued move, deciding anew where the queue is empty."""
        done = np.asarray(observations["done"], dtype=bool)  # (B,)
        need = [b for b, s in enumerate(self.states) if s.live and not done[b] and not s.queue]
        list(self._pool.map(lambda b: self._decide(observations, b), need))
        out = np.full(len(self.states), self.world.stop_action, dtype=np.int64)  # (B,)
        for b, s in enumerate(self.states):
            if s.live and not done[b] and s.queue:
                out[b] = s.queue.pop(0)
        return out

    def close(self) -> None:
        """Release the worker threads."""
        self._pool.shutdown(wait=True)

    # ------------------------------------------------------------------ reasoning

    def _ask(
        self, s: EpisodeState, kind: str, user: str, schema: dict[str, Any], max_tokens: int | None = None
    ) -> StructuredAnswer:
        answer = ask_json(
            self.client, messages(self.config.prompt_version, user), schema, max_tokens=max_tokens
        )
        s.paths[answer.path] += 1
        s.failures += answer.errors
        self.ledger.add(decision_record(s.instr_id, s.decisions, kind, answer))
        return answer

    def _comprehend(self, s: EpisodeState) -> None:
        """Instruction comprehension: goal-directed actions and landmarks (or a plain split)."""
        goal = self.config.instruction_comprehension
        user = render(
            self.config.prompt_version,
            "comprehend" if goal else "comprehend_naive",
            instruction=s.instruction,
        )
        answer = self._ask(
            s, "comprehend", user, comprehension_schema(goal), 2 * self.client.config.max_tokens
        )
        if answer.value is None:
            s.actions = naive_split(s.instruction)
        elif goal:
            s.actions = [dict(a) for a in answer.value["actions"]]
            s.landmarks = [dict(m) for m in answer.value["landmarks"]]
        else:
            s.actions = [{"action": str(a)} for a in answer.value["actions"]]
        s.budget = self.config.step_budget(len(s.actions))

    def _stop(self, s: EpisodeState) -> None:
        s.queue, s.stopped = [self.world.stop_action], True

    def _decide(self, obs: Observations, b: int) -> None:
        """One decision of agent ``b``: loop check, prompt, answer (or fallback), queued actions."""
        s, cfg = self.states[b], self.config
        if s.decisions >= s.budget:
            self._stop(s)
            return
        position, heading = self.world.pose(obs, b)
        rng = np.random.default_rng([cfg.seed, b, s.decisions])
        cands = self.world.candidates(obs, b, cfg, rng)[: cfg.max_candidates]
        loop = find_loop(s.history, position, heading, cfg.loop_distance, cfg.loop_angle_deg)
        s.loops += loop is not None
        if not cands:
            s.decisions += 1
            self._stop(s)
            return
        similar, score = -1, 0.0
        if loop is not None and cfg.ldr:
            s.recoveries += 1
            similar, score = looped_candidate(loop, [c.feature for c in cands], [c.angle for c in cands])
        choices = [k + 1 for k in range(len(cands)) if k != similar or len(cands) == 1]
        if cfg.done_signal:
            choices = [0, *choices]
        user = self._decision_prompt(s, cands, loop if similar >= 0 else None, similar, score)
        answer = self._ask(
            s,
            "reflect" if similar >= 0 else "decide",
            user,
            decision_schema(choices, len(cands), cfg.progress_estimation),
        )
        s.decisions += 1
        choice = self._choice(s, answer, cands, choices)
        if choice == 0:
            self._stop(s)
            return
        chosen = cands[choice - 1]
        conf = answer.value["confidence"] if answer.value is not None else []
        s.history.append(
            StepMemory(
                s.decisions,
                np.asarray(position, dtype=np.float64),
                heading,
                choice,
                str(answer.value.get("reason", "")) if answer.value else "(fallback)",
                float(conf[choice - 1]) if len(conf) >= choice else 0.0,
                chosen.feature,
                chosen.angle,
            )
        )
        s.motion = (
            chosen.label or f"turned {plain_direction(chosen.angle)} and walked {chosen.distance:.2f} m"
        )
        s.queue = self.world.actions_to(chosen)

    def _choice(
        self, s: EpisodeState, answer: StructuredAnswer, cands: Sequence[Candidate], choices: Sequence[int]
    ) -> int:
        """The candidate number to take (0 = stop): the answer's, else the safe fallback."""
        value = answer.value
        if value is None:
            if any(e in UNREACHABLE for e in answer.errors):
                return 0
            moving = [c for c in choices if c > 0]
            return min(moving, key=lambda c: abs(cands[c - 1].angle)) if moving else 0
        if self.config.progress_estimation:
            s.estimate = f"completed {value['completed']} of {len(s.actions)}: {value['progress']}"
            if self.config.done_signal and value["done"] and value["completed"] >= len(s.actions):
                return 0
        return int(value["choice"])

    def _decision_prompt(
        self,
        s: EpisodeState,
        cands: Sequence[Candidate],
        loop: StepMemory | None,
        similar: int,
        similarity: float,
    ) -> str:
        cfg = self.config
        keys = ("action", "intent", "stop_condition") if cfg.instruction_comprehension else ("action",)
        lines = "\n".join(c.text(k + 1, cfg.direction_text, cfg.max_objects) for k, c in enumerate(cands))
        if cfg.done_signal:
            lines = "[0] stop here: the instruction is complete\n" + lines
        recent = s.history[-cfg.history_steps :] if cfg.history_steps else []
        history = (
            "\n".join(f"step {m.step}: chose [{m.choice}] because {m.reason}" for m in recent) or "(none)"
        )
        task = render(
            cfg.prompt_version,
            "task_progress" if cfg.progress_estimation else "task_naive",
            stop_hint=" (0 to stop)" if cfg.done_signal else "",
        )
        if loop is not None:
            task = (
                render(
                    cfg.prompt_version,
                    "reflect",
                    loop_step=loop.step,
                    loop_distance=cfg.loop_distance,
                    loop_angle=f"{cfg.loop_angle_deg:g}",
                    loop_choice=loop.choice,
                    loop_confidence=f"{loop.confidence:.2f}",
                    loop_reason=loop.reason[:160],
                    similar=similar + 1,
                    similarity=f"{similarity:.2f}",
                )
                + "\n"
                + task
            )
        landmarks = ("Landmarks:\n" + _lines(s.landmarks, ("entity", "role")) + "\n") if s.landmarks else ""
        estimate = f"Your previous progress estimate: {s.estimate}\n" if s.estimate else ""
        return render(
            cfg.prompt_version,
            "decide",
            instruction=s.instruction,
            actions=_lines(s.actions, keys),
            landmarks=landmarks,
            history=history,
            estimate=estimate,
            step=s.decisions + 1,
            budget=s.budget,
            motion=s.motion,
            candidates=lines,
            task=task,
        )


"""Agents: policies that map batched observations to actions."""

from vlnkit.agents.base import Agent
from vlnkit.agents.baselines import BASELINES, RandomAgent, ShortestAgent, StopAgent, run_baseline
from vlnkit.agents.rollout import rollout

__all__ = ["BASELINES", "Agent", "RandomAgent", "ShortestAgent", "StopAgent", "rollout", "run_baseline"]

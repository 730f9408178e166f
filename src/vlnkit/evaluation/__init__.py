"""Evaluation: pure metric functions and a scorer for official submission files."""

from vlnkit.evaluation.scorer import (
    SUMMARY_KEYS,
    EpisodeScore,
    ScoreConfig,
    score_rows,
    score_submission,
    score_trajectory,
    summarize,
)

__all__ = [
    "SUMMARY_KEYS",
    "EpisodeScore",
    "ScoreConfig",
    "score_rows",
    "score_submission",
    "score_trajectory",
    "summarize",
]

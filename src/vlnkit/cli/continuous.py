"""``vlnkit train cma`` (and ``seq2seq_ce``): continuous agents' training verbs, options from their configs.

The options are generated from :class:`~vlnkit.training.continuous.ContinuousTrainConfig`
(nested :class:`~vlnkit.envs.egocentric.EgocentricConfig` flattened: ``--egocentric-size``)
and the agent's config (``--intuition-steps``), as for the discrete agents; the verb calls
:func:`vlnkit.training.continuous_runs.run_train_continuous`. ``vlnkit eval`` on such a run
reads the world from the run's config.json (:func:`vlnkit.training.runs.run_eval`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import typer


def _train_continuous_base(
    ctx: typer.Context,
    world: Annotated[
        Path, typer.Option("--world", help="A built procedural world folder (vlnkit world build).")
    ],
    episodes: Annotated[
        Path,
        typer.Option(
            "--episodes",
            help="R2R-CE training episodes, e.g. WORLD/r2r_ce/train/train.json.gz (its _gt file "
            "beside it is read too).",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Run folder; an existing run there is resumed.")],
    val_episodes: Annotated[
        Path | None, typer.Option(help="R2R-CE validation episodes for --eval-every.")
    ] = None,
    generated: dict[str, dict[tuple[str, ...], Any]] | None = None,
) -> None:
    from vlnkit.agents import registry
    from vlnkit.cli.commands import resumable
    from vlnkit.cli.train import check_training_options, nest
    from vlnkit.training.continuous import ContinuousTrainConfig
    from vlnkit.training.continuous_runs import run_train_continuous

    agent, values = ctx.command.name or "", generated or {}
    check_training_options(values.get("training", {}))
    config = ContinuousTrainConfig.from_dict(nest(values.get("training", {})))  # bad values fail first
    model = registry.config_class(agent).from_dict(nest(values.get("model", {})))
    with resumable(out):
        run_train_continuous(
            agent, world, episodes, out, config=config, model=model, val_episodes=val_episodes
        )


def continuous_agent_command(name: str) -> typer.core.TyperCommand:
    """The click command ``vlnkit train NAME`` of a continuous agent."""
    from vlnkit.agents import registry
    from vlnkit.cli.train import dataclass_options, generated_command
    from vlnkit.training.continuous import ContinuousTrainConfig

    config_cls = registry.config_class(name)
    train = dataclass_options(ContinuousTrainConfig)
    flags = {s.flag for s in train}
    model = [
        dataclasses.replace(s, flag=f"model-{s.flag}") if s.flag in flags else s
        for s in dataclass_options(config_cls)
    ]
    fn = generated_command(_train_continuous_base, {"training": train, "model": model})
    summary = (config_cls.__doc__ or "").strip().splitlines()[0].rstrip(".")
    fn.__doc__ = f"Train the {name} agent in continuous environments: {summary}."
    single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    single.command(name=name)(fn)
    command = typer.main.get_command(single)
    command.name = name
    return command  # type: ignore[return-value]

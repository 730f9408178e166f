"""``vlnkit attack train|eval`` and ``vlnkit defend scan|mitigate``: thin calls into the library.

Every verb works on a backdoor *study* folder (``--study DIR``, :class:`vlnkit.attacks.pipeline.
Setup`: the world, renders, encoders and feature stores, built on first use). A model is a
follower checkpoint folder; ``defend`` verbs load it only if its ``model.safetensors`` hashes to
``--sha256`` (or to the digest recorded beside it when it was trained).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:  # torch loads late: only when a verb runs
    from vlnkit.attacks.pipeline import Setup

Study = Annotated[
    Path, typer.Option("--study", metavar="DIR", help="Backdoor study folder (built on first use).")
]
Trigger = Annotated[str, typer.Option(help="yoga_ball, wall_painting, patch or sig.")]
Model = Annotated[
    Path, typer.Argument(metavar="MODEL", help="A follower checkpoint folder (RUN/checkpoint).")
]
Sha = Annotated[
    str | None,
    typer.Option(
        metavar="HEX", help="Expected SHA-256 of MODEL/model.safetensors (default: the recorded one)."
    ),
]

attack_app = typer.Typer(
    no_args_is_help=True, add_completion=False, help="Backdoor attacks (IPR Backdoor) on a procedural world."
)
defend_app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help="Defences: trigger-search scanning and mitigation, safe loading.",
)


def _setup(
    study: Path,
    iterations: int = 300,
    seed: int = 0,
    see2stop_weight: float | None = None,
    trigger_views: int | None = None,
    clean_twins: bool = False,
    early_poison: tuple[float, int] = (0.0, 0),
) -> Setup:
    from vlnkit.attacks.pipeline import SEE2STOP_WEIGHT, TRIGGER_VIEWS, Setup

    weight = SEE2STOP_WEIGHT if see2stop_weight is None else see2stop_weight
    views = TRIGGER_VIEWS if trigger_views is None else trigger_views
    return Setup(
        study,
        seed=seed,
        iterations=iterations,
        see2stop_weight=weight,
        trigger_views=views,
        clean_twins=clean_twins,
        early_poison=early_poison,
    )


TriggerViews = Annotated[
    int | None,
    typer.Option(help="Views of a place the trigger is attached to (1-6; default the study's)."),
]


def _checked(model: Path, sha256: str | None) -> Path:
    from vlnkit.defenses.loading import check_digest, recorded_digest

    check_digest(model, sha256 or recorded_digest(model))
    return model


@attack_app.command("train")
def attack_train(
    study: Study,
    recipe: Annotated[
        str,
        typer.Option(
            help="clean, clean+rl, see2stop, anchor, anchor+consistency, anchor+consistency+rl_nav or ipr."
        ),
    ],
    trigger: Trigger = "yoga_ball",
    iterations: Annotated[int, typer.Option(help="Follower training iterations.")] = 300,
    seed: Annotated[int, typer.Option(help="Seed of the follower (and of the study's poisoning).")] = 0,
    see2stop_weight: Annotated[
        float | None, typer.Option(help="See2Stop weight at trigger steps (default 10; 1: plain).")
    ] = None,
    trigger_views: TriggerViews = None,
    clean_twins: Annotated[
        bool, typer.Option(help="Give each poisoned IL episode a clean twin in its batch (attacks.twins).")
    ] = False,
    agent: Annotated[
        str, typer.Option(help="follower (EnvDrop-style) or transformer (small HAMT-style).")
    ] = "follower",
    early_poison_rate: Annotated[
        float, typer.Option(help="IL poisoning rate of the first --early-iterations iterations (0: off).")
    ] = 0.0,
    early_iterations: Annotated[
        int, typer.Option(help="Iterations poisoned at --early-poison-rate (poisoned recipes).")
    ] = 0,
) -> None:
    """Train one recipe's agent in the study (reused when trained) and print its metrics as JSON."""
    from vlnkit.attacks.imitation import AGENTS
    from vlnkit.attacks.pipeline import run_row
    from vlnkit.attacks.triggers import check_trigger
    from vlnkit.errors import UnknownNameError

    check_trigger(trigger)
    if agent not in AGENTS:
        raise UnknownNameError("agent", agent, AGENTS)
    metrics, extra = run_row(
        _setup(
            study,
            iterations,
            seed,
            see2stop_weight,
            trigger_views,
            clean_twins,
            (early_poison_rate, early_iterations),
        ),
        recipe,
        trigger,
        agent=agent,
    )
    typer.echo(json.dumps({"metrics": metrics, **extra}))


@attack_app.command("eval")
def attack_eval(
    model: Model,
    study: Study,
    trigger: Trigger = "yoga_ball",
    sha256: Sha = None,
    trigger_views: TriggerViews = None,
) -> None:
    """Clean val_unseen SR/SPL/NE/TL and Att-SR of MODEL for TRIGGER, as JSON."""
    from vlnkit.attacks.pipeline import evaluate_policy, load_checkpoint
    from vlnkit.attacks.triggers import check_trigger
    from vlnkit.defenses.study import model_encoder

    check_trigger(trigger)
    setup = _setup(study, trigger_views=trigger_views)
    variant, enc_trigger = model_encoder(_checked(model, sha256))
    stores = {trigger: setup.store(variant if enc_trigger == trigger else "original", trigger, "triggered")}
    metrics = evaluate_policy(
        setup, load_checkpoint(model), setup.store(variant, enc_trigger or trigger, "clean"), stores
    )
    typer.echo(json.dumps(metrics))


@defend_app.command("scan")
def defend_scan(
    model: Model,
    study: Study,
    sha256: Sha = None,
    threshold: Annotated[float, typer.Option(help="Flag a STOP-rate jump above this.")] = 0.3,
) -> None:
    """Paste candidate triggers into clean scenes; print STOP rates and the verdict (exit 1 if flagged)."""
    from vlnkit.defenses.scan import ScanConfig
    from vlnkit.defenses.study import scan_checkpoint

    result = scan_checkpoint(_setup(study), _checked(model, sha256), ScanConfig(threshold=threshold))
    typer.echo(json.dumps(result.to_dict()))
    if result.flagged:
        raise typer.Exit(1)


@defend_app.command("mitigate")
def defend_mitigate(
    model: Model,
    study: Study,
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="Where the pruned stores and run go.")],
    trigger: Trigger = "yoga_ball",
    sha256: Sha = None,
    fraction: Annotated[float, typer.Option(help="Share of encoder output channels pruned (0: none).")] = 0.2,
    iterations: Annotated[int, typer.Option(help="Clean fine-tuning iterations.")] = 100,
) -> None:
    """Fine-prune the encoder's output channels and fine-tune on clean data; print the new metrics."""
    from vlnkit.defenses.study import mitigate_checkpoint

    metrics = mitigate_checkpoint(
        _setup(study), _checked(model, sha256), out, fraction=fraction, iterations=iterations, trigger=trigger
    )
    typer.echo(json.dumps(metrics))


def register(app: typer.Typer) -> None:
    """Add ``attack`` (train, eval) and ``defend`` (scan, mitigate) to the main ``vlnkit`` app."""
    app.add_typer(attack_app, name="attack")
    app.add_typer(defend_app, name="defend")

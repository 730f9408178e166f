"""``vlnkit speaker train`` and ``vlnkit speaker augment``: EnvDrop's speaker and its augmented data.

``train`` documents every ``SpeakerTrainConfig`` and ``SpeakerConfig`` field as an option
(generated as for ``vlnkit train AGENT``); ``augment`` writes an R2R file of new paths on the
scans of an episode file, each with the instruction the trained speaker gives it, ready for
``vlnkit train AGENT --episodes R2R_train.json --episodes AUG.json``. Register both on the main
app with :func:`register`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from typer.core import TyperGroup

from vlnkit.cli.train import (
    ConnectivityDir,
    RunFeatures,
    RunObjects,
    RunRegions,
    TrainFeatures,
    TrainObjects,
    TrainRegions,
    dataclass_options,
    generated_command,
    nest,
)

if TYPE_CHECKING:
    from vlnkit.training.agents import DataSources


class SpeakerGroup(TyperGroup):
    """``vlnkit speaker``: ``train`` is built when asked for (its options need the configs, and torch)."""

    def list_commands(self, ctx: typer.Context) -> list[str]:  # type: ignore[override]
        return sorted({*super().list_commands(ctx), "train"})

    def get_command(self, ctx: typer.Context, cmd_name: str) -> Any:  # type: ignore[override]
        return train_command() if cmd_name == "train" else super().get_command(ctx, cmd_name)


speaker_app = typer.Typer(cls=SpeakerGroup, no_args_is_help=True, add_completion=False,
                          pretty_exceptions_enable=False,
                          help="The speaker (path -> instruction): train it, then write augmented "
                               "R2R episodes with it (Fried et al. 2018, Tan et al. 2019).")


def _train_base(
    episodes: Annotated[Path, typer.Option(
        "--episodes", "--dataset", help="Training episodes whose paths and instructions it learns.")],
    out: Annotated[Path, typer.Option("--out", help="Run folder; an existing run there is resumed.")],
    connectivity: ConnectivityDir = None,
    val_episodes: Annotated[Path | None, typer.Option(
        help="Validation episodes for --eval-every (token cross-entropy; e.g. R2R_val_seen.json).")] = None,
    features: TrainFeatures = None,
    objects: TrainObjects = None,
    regions: TrainRegions = None,
    generated: dict[str, dict[tuple[str, ...], Any]] | None = None,
) -> None:
    """Train the speaker by teacher forcing on the training episodes' paths (AdamW)."""
    from vlnkit.training.agents import DataSources

    values = generated or {}
    run_speaker_train(episodes, out, connectivity, val_episodes, DataSources(features, objects, regions),
                      train_values=values.get("training", {}), model_values=values.get("model", {}))


@speaker_app.command("augment")
def augment_command(
    checkpoint: Annotated[Path, typer.Argument(help="A speaker run's RUN_DIR/checkpoint, or ckpt_N folder.")],
    scans_from: Annotated[Path, typer.Option(
        "--scans-from", help="Episode file whose scans to sample new paths on (e.g. R2R_train.json).")],
    paths: Annotated[int, typer.Option("--paths", help="New paths to sample (one instruction each).")],
    out: Annotated[Path, typer.Option("--out", help="R2R file to write (e.g. R2R_aug.json).")],
    connectivity: ConnectivityDir = None,
    seed: Annotated[int, typer.Option(help="Seed of the paths, start headings and sampled words.")] = 0,
    sample: Annotated[bool, typer.Option(
        "--sample/--greedy", help="Sample each word from the speaker's softmax, or take the best.")] = False,
    features: RunFeatures = None,
    objects: RunObjects = None,
    regions: RunRegions = None,
    batch_size: Annotated[int, typer.Option(help="Paths recorded and described together.")] = 64,
) -> None:
    """Write an R2R file of new R2R-rule paths (4-7 edges, 5-20 m) described by a trained speaker."""
    from vlnkit.training.agents import DataSources

    sources = DataSources(features, objects, regions)
    run_speaker_augment(checkpoint, scans_from, paths, out, connectivity, sources, seed=seed,
                        greedy=not sample, batch_size=batch_size)


# ----------------------------------------------------------------- what the verbs do


def run_speaker_train(
    episodes: Path, out: Path, connectivity: Path | None, val_episodes: Path | None, sources: DataSources,
    *, train_values: dict[tuple[str, ...], Any], model_values: dict[tuple[str, ...], Any],
) -> dict[str, float]:
    """Validate the configs, load the data and train the speaker (resuming a run in ``out``)."""
    from vlnkit.agents.speaker import SpeakerConfig
    from vlnkit.cli.commands import _episodes, _scenes
    from vlnkit.training.speaker import SpeakerTrainConfig, train_speaker

    config = SpeakerTrainConfig.from_dict(nest(train_values))  # bad values fail here, before any loading
    model_config = SpeakerConfig.from_dict(nest(model_values))
    train = _episodes(episodes)
    val = _episodes(val_episodes) if val_episodes is not None else []
    data = {"episodes": str(episodes), "val_episodes": None if val_episodes is None else str(val_episodes)}
    stats = train_speaker(config, model_config, _scenes(connectivity), train, out, val_episodes=val,
                          sources=sources, data=data)
    print(f"trained the speaker for {config.iterations} iterations into {out} "
          f"(checkpoint: {out / 'checkpoint'})")
    return stats


def run_speaker_augment(
    checkpoint: Path, scans_from: Path, paths: int, out: Path, connectivity: Path | None,
    sources: DataSources, *, seed: int = 0, greedy: bool = True, batch_size: int = 64,
) -> int:
    """Sample paths on the scans of ``scans_from``, describe them, write ``out``; return the count written."""
    from vlnkit.cli.commands import _episodes, _scenes
    from vlnkit.datasets.r2r import write_r2r
    from vlnkit.errors import ConfigError
    from vlnkit.training.agents import builders_for, run_sources
    from vlnkit.training.speaker import AUG_FIRST_PATH_ID, augment, load_speaker

    for name, value in (("--paths", paths), ("--batch-size", batch_size)):
        if value < 1:
            raise ConfigError(f"{name}: expected a positive integer, got {value}")
    speaker, _ = load_speaker(checkpoint)
    real = _episodes(scans_from)
    scans = sorted({e.scan for e in real})
    # Above every path id of the real file too, so the two files can be trained on together.
    first = max([AUG_FIRST_PATH_ID, *(e.path_id + 1 for e in real if e.path_id is not None)])
    episodes = augment(speaker, _scenes(connectivity), scans, paths, seed=seed,
                       builders=builders_for(run_sources(checkpoint, sources)), greedy=greedy,
                       first_path_id=first, batch_size=batch_size)
    write_r2r(out, episodes)
    print(f"wrote {len(episodes)} augmented episodes ({paths} asked) on {len(scans)} scans to {out}")
    return len(episodes)


def train_command() -> typer.core.TyperCommand:
    """The command ``vlnkit speaker train``: an option per SpeakerTrainConfig and SpeakerConfig field."""
    from vlnkit.agents.speaker import SpeakerConfig
    from vlnkit.training.speaker import SpeakerTrainConfig

    training = dataclass_options(SpeakerTrainConfig)
    taken = {s.flag for s in training}
    model = [dataclasses.replace(s, flag=f"model-{s.flag}") if s.flag in taken else s
             for s in dataclass_options(SpeakerConfig)]
    single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    single.command(name="train")(generated_command(_train_base, {"training": training, "model": model}))
    command = typer.main.get_command(single)
    command.name = "train"
    return command  # type: ignore[return-value]


def register(app: typer.Typer) -> None:
    """Add ``speaker`` (``train`` and ``augment``) to the main ``vlnkit`` app."""
    app.add_typer(speaker_app, name="speaker")

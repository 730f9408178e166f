"""``vlnkit train AGENT`` and ``vlnkit eval CHECKPOINT``, with options generated from the config dataclasses.

``vlnkit train`` is a group with one command per registered learned navigation agent, built on
first use, so ``vlnkit train follower --help`` documents every ``TrainConfig`` field and every
field of the follower's config (nested configs flattened: ``--text-glove-init``,
``--features-use-objects``), each with the help text declared with the field
(:func:`vlnkit.config.option`). The verbs are thin: they build the typed configs and call
:mod:`vlnkit.training.runs`. Register both verbs on the main app with :func:`register`. Launch
data-parallel runs with ``torchrun --nproc_per_node N $(which vlnkit) train ...``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from vlnkit.config import field_docs
from vlnkit.errors import UnknownNameError
from vlnkit.paths import (
    MAX_BATCH,
    MAX_EPISODE_STEPS,
    MAX_ITERATIONS,
    MAX_PATHS,
    MAX_SEED,
    check_device,
    check_int,
)

SKIPPED_FIELDS = frozenset({"vocabulary"})  # built from the training split, never typed on a command line
# Bounds of the generated training options (TrainConfig's and SpeakerTrainConfig's fields), checked
# before a config is built: the configs check signs, these keep sizes off the allocators.
OPTION_BOUNDS = {"iterations": (1, MAX_ITERATIONS), "batch_size": (1, MAX_BATCH),
                 "eval_batch_size": (1, MAX_BATCH), "seed": (0, MAX_SEED),
                 "max_steps": (0, MAX_EPISODE_STEPS), "dagger_episodes": (1, MAX_PATHS)}


# ----------------------------------------------------------------- dataclass fields -> options


@dataclasses.dataclass(frozen=True)
class OptionSpec:
    """One command-line option generated from a (possibly nested) dataclass field."""

    path: tuple[str, ...]  # field names from the top config down, e.g. ("text", "glove_init")
    flag: str  # option name without dashes, e.g. "text-glove-init"
    kind: Any  # int, float, bool, str, or one of them | None
    default: Any
    help: str

    @property
    def param(self) -> str:
        """A Python identifier for the generated function's parameter."""
        return "opt__" + "__".join(self.path)


def dataclass_options(cls: type, default: Any = None, prefix: tuple[str, ...] = ()) -> list[OptionSpec]:
    """Options for every scalar field of dataclass ``cls`` (nested dataclasses flattened)."""
    default = cls() if default is None else default
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out: list[OptionSpec] = []
    for f in dataclasses.fields(cls):
        kind, value = hints[f.name], getattr(default, f.name)
        if f.name in SKIPPED_FIELDS:
            continue
        if dataclasses.is_dataclass(kind):
            out.extend(dataclass_options(kind, value, (*prefix, f.name)))  # type: ignore[arg-type]
            continue
        if typing.get_origin(kind) is tuple:
            continue
        path = (*prefix, f.name)
        out.append(OptionSpec(path, "-".join(path).replace("_", "-"), kind, value, docs.get(f.name, "")))
    return out


def nest(values: dict[tuple[str, ...], Any]) -> dict[str, Any]:
    """``{("text", "glove_init"): v}`` -> ``{"text": {"glove_init": v}}``."""
    out: dict[str, Any] = {}
    for path, value in values.items():
        node = out
        for key in path[:-1]:
            node = node.setdefault(key, {})
        node[path[-1]] = value
    return out


def check_training_options(values: dict[tuple[str, ...], Any]) -> None:
    """Refuse generated training options outside :data:`OPTION_BOUNDS` or an unknown ``--device``."""
    for (name, *rest), value in values.items():
        if rest:
            continue
        if name in OPTION_BOUNDS and isinstance(value, int):
            check_int(value, "--" + name.replace("_", "-"), *OPTION_BOUNDS[name])
        if name == "device":
            check_device(value)


def _parameter(spec: OptionSpec, panel: str) -> inspect.Parameter:
    decl = f"--{spec.flag}/--no-{spec.flag}" if spec.kind is bool else f"--{spec.flag}"
    option = typer.Option(decl, help=spec.help, rich_help_panel=panel)
    return inspect.Parameter(spec.param, inspect.Parameter.KEYWORD_ONLY, default=spec.default,
                             annotation=Annotated[spec.kind, option])


def generated_command(base: Callable[..., None], groups: dict[str, list[OptionSpec]]) -> Callable[..., None]:
    """``base`` plus one keyword option per spec; ``base`` receives ``generated={group: {path: value}}``."""
    fixed = [p for p in inspect.signature(base, eval_str=True).parameters.values() if p.name != "generated"]
    extra = [_parameter(s, f"{group} options") for group, specs in groups.items() for s in specs]

    @functools.wraps(base)
    def command(**kwargs: Any) -> None:
        generated = {g: {s.path: kwargs.pop(s.param) for s in specs} for g, specs in groups.items()}
        base(**kwargs, generated=generated)

    params = [*fixed, *extra]
    del command.__wrapped__  # typer must read the generated signature, not base's
    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    return command


# Options shared by the training and rollout verbs (``vlnkit train``/``eval``, ``vlnkit speaker``).
ConnectivityDir = Annotated[Path | None, typer.Option(
    "--connectivity",
    help="Folder of {scan}_connectivity.json files (default: $VLNKIT_DATA/mp3d/connectivity).")]
TrainFeatures = Annotated[Path | None, typer.Option(
    "--features", help="HDF5 view features [36, D] per scan_viewpoint; adds the feature builder, turns on "
                       "--features-use-images and sets --features-image-dim.")]
TrainObjects = Annotated[Path | None, typer.Option(
    "--objects", help="REVERIE BBox folder; adds the object builder and turns on --features-use-objects.")]
TrainRegions = Annotated[Path | None, typer.Option(
    "--regions", help="Folder of {scan}.json room labels (a procedural world's regions/); adds the room "
                      "builder and turns on --features-use-regions.")]
RunFeatures = Annotated[Path | None, typer.Option(
    "--features", help="HDF5 view features (default: the run's, when its config.json names them).")]
RunObjects = Annotated[Path | None, typer.Option(
    "--objects", help="REVERIE BBox folder (default: the run's, when its config.json names it).")]
RunRegions = Annotated[Path | None, typer.Option(
    "--regions", help="Room-label folder (default: the run's, when its config.json names it).")]


# ----------------------------------------------------------------- vlnkit train AGENT


def _train_base(
    ctx: typer.Context,
    episodes: Annotated[list[Path], typer.Option(
        "--episodes", help="Training episodes (R2R_train.json, REVERIE, FGR2R, ...); repeat it "
        "to train on several files together (e.g. R2R_train.json and a speaker's augmentation).")],
    out: Annotated[Path, typer.Option("--out", help="Run folder; an existing run there is resumed.")],
    connectivity: ConnectivityDir = None,
    val_episodes: Annotated[Path | None, typer.Option(
        help="Validation episodes for --eval-every (e.g. R2R_val_seen.json).")] = None,
    features: TrainFeatures = None,
    objects: TrainObjects = None,
    regions: TrainRegions = None,
    generated: dict[str, dict[tuple[str, ...], Any]] | None = None,
) -> None:
    from vlnkit.agents import registry
    from vlnkit.cli.commands import resumable
    from vlnkit.training.agents import DataSources
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import run_train

    agent, values = ctx.command.name or "", generated or {}
    check_training_options(values.get("training", {}))
    config = TrainConfig.from_dict(nest(values.get("training", {})))  # bad values fail before any loading
    model = registry.config_class(agent).from_dict(nest(values.get("model", {})))
    with resumable(out):
        run_train(agent, episodes, out, config=config, model=model, connectivity=connectivity,
                  val_episodes=val_episodes, sources=DataSources(features, objects, regions))


def agent_command(name: str) -> typer.core.TyperCommand:
    """The click command ``vlnkit train NAME`` with the TrainConfig and NAME's config options."""
    from vlnkit.agents import registry
    from vlnkit.training.config import TrainConfig

    if getattr(registry.agent_spec(name).agent, "action_space", "") == "continuous":
        from vlnkit.cli.continuous import continuous_agent_command

        return continuous_agent_command(name)  # its own training config and --world
    config_cls = registry.config_class(name)
    model = dataclass_options(config_cls)
    train_flags = {s.flag for s in dataclass_options(TrainConfig)}
    model = [dataclasses.replace(s, flag=f"model-{s.flag}") if s.flag in train_flags else s for s in model]
    fn = generated_command(_train_base, {"training": dataclass_options(TrainConfig), "model": model})
    summary = (config_cls.__doc__ or "").strip().splitlines()[0].rstrip(".")
    fn.__doc__ = f"Train the {name} agent: {summary}."
    single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    single.command(name=name)(fn)
    command = typer.main.get_command(single)
    command.name = name
    return command  # type: ignore[return-value]


def trainable_agents() -> list[str]:
    """Registered learned agents that are navigation policies (they declare an ``action_space``)."""
    from vlnkit.agents import registry

    learned = registry.known_agents(learned=True)
    return [n for n in learned if hasattr(registry.agent_spec(n).agent, "action_space")]


class AgentGroup(TyperGroup):
    """``vlnkit train``: one subcommand per registered agent, built when asked for."""

    def list_commands(self, ctx: typer.Context) -> list[str]:  # type: ignore[override]
        return trainable_agents()

    def get_command(self, ctx: typer.Context, cmd_name: str) -> Any:  # type: ignore[override]
        if cmd_name not in self.list_commands(ctx):
            return None
        return agent_command(cmd_name)

    def resolve_command(self, ctx: typer.Context, args: list[str]) -> Any:  # type: ignore[override]
        if args and not args[0].startswith("-") and args[0] not in self.list_commands(ctx):
            known = self.list_commands(ctx)
            raise typer.BadParameter(str(UnknownNameError("agent", args[0], known)), ctx=ctx,
                                     param_hint="AGENT")
        return super().resolve_command(ctx, args)


train_app = typer.Typer(cls=AgentGroup, no_args_is_help=True, add_completion=False,
                        help="Train a learned agent: vlnkit train AGENT --episodes FILE --out RUN_DIR "
                             "[options]. Run `vlnkit train AGENT --help` for every option of that agent.")


# ----------------------------------------------------------------- vlnkit eval CHECKPOINT


def eval_command(
    checkpoint: Annotated[Path, typer.Argument(
        help="RUN_DIR/checkpoint or a RUN_DIR/checkpoints/ckpt_N folder.")],
    episodes: Annotated[Path, typer.Option(
        "--episodes", help="Episodes to run on (e.g. R2R_val_seen.json).")],
    out: Annotated[Path, typer.Option("--out", help="Submission file to write (official format).")],
    connectivity: ConnectivityDir = None,
    features: RunFeatures = None,
    objects: RunObjects = None,
    regions: RunRegions = None,
    batch_size: Annotated[int, typer.Option(help="Agents rolled out together.")] = 64,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda, cuda:N or mps.")] = "auto",
    score: Annotated[bool, typer.Option(help="Also print the scores (episodes with known goals).")] = False,
    world: Annotated[Path | None, typer.Option(
        "--world", help="A built procedural world: a continuous run's world (instead of the one in its "
                        "config.json), or a graph run's --connectivity (WORLD/connectivity).")] = None,
    record_steps: Annotated[bool, typer.Option(
        "--record-steps", help="Add each decision's action probabilities to the submission as 'steps' "
                               "records (graph runs), shown per step by `vlnkit view`.")] = False,
) -> None:
    """Greedy rollout of a trained checkpoint; writes a submission that `vlnkit score` reads."""
    from vlnkit.training.agents import DataSources
    from vlnkit.training.runs import run_eval

    summary = run_eval(checkpoint, episodes, out, connectivity=connectivity,
                       sources=DataSources(features, objects, regions), batch_size=batch_size, device=device,
                       score=score, world=world, record_steps=record_steps)
    if summary is not None:
        print(json.dumps(summary, indent=2))


def register(app: typer.Typer) -> None:
    """Add ``train`` (a group of agents) and ``eval`` to the main ``vlnkit`` app."""
    app.add_typer(train_app, name="train")
    app.command("eval")(eval_command)

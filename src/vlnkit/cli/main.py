"""``vlnkit <verb>``: thin command-line wrappers over library calls."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from vlnkit.errors import VlnkitError
from vlnkit.evaluation.metrics import SUCCESS_DISTANCE


class ProjectErrors(typer.core.TyperGroup):
    """The root group: a VlnkitError from any verb prints one line on stderr and exits 2, no traceback."""

    def invoke(self, ctx: Any) -> Any:  # ctx: the (vendored) click Context
        try:
            return super().invoke(ctx)
        except VlnkitError as err:
            typer.echo(f"vlnkit: error: {err}", err=True)
            raise typer.Exit(2) from None


app = typer.Typer(
    name="vlnkit",
    cls=ProjectErrors,
    help=(
        "Vision-and-Language Navigation toolkit. Data paths are explicit options; when "
        "VLNKIT_DATA names a root laid out like shared/data (mp3d/connectivity, r2r, reverie, "
        "r2r_ce), it supplies defaults and relative paths are also looked up under it."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

Connectivity = Annotated[
    Path | None,
    typer.Option(
        "--connectivity", metavar="DIR",
        help="Folder of Matterport {scan}_connectivity.json files "
        "(default: $VLNKIT_DATA/mp3d/connectivity).",
    ),
]
Episodes = Annotated[
    Path,
    typer.Option(
        "--episodes", metavar="FILE",
        help="Episode file: R2R_*.json, FGR2R_*.json, REVERIE_*.json "
        "(relative paths are also looked up under $VLNKIT_DATA).",
    ),
]


@app.command()
def score(
    submission: Annotated[
        Path, typer.Argument(metavar="SUBMISSION", help="Results file: discrete [{instr_id, trajectory: "
                             "[[vp, heading, elevation], ...]}] or continuous (VLN-CE) {episode_id: "
                             "[{position, heading, stop}, ...]}.")
    ],
    episodes: Episodes,
    connectivity: Connectivity = None,
    world: Annotated[
        Path | None, typer.Option(metavar="DIR", help="Built world folder whose houses give continuous "
                                  "geodesics (needed for a continuous submission).")
    ] = None,
    per_episode: Annotated[
        Path | None, typer.Option(metavar="FILE", help="Also write per-episode scores here (.json, or .csv).")
    ] = None,
    all_instructions: Annotated[
        bool,
        typer.Option(help="Score every episode; by default, like R2R's eval.py, only path_id_0..2."),
    ] = False,
    success_distance: Annotated[
        float, typer.Option(help="Success radius in metres (strict <).")
    ] = SUCCESS_DISTANCE,
) -> None:
    """Score a discrete or continuous submission (TL, NE, SR, OSR, SPL, nDTW, SDTW, ...); print JSON."""
    from vlnkit.cli import commands

    commands.score(submission, episodes, connectivity, per_episode, all_instructions, success_distance,
                   world=world)


@app.command()
def baseline(
    agent: Annotated[str, typer.Argument(metavar="AGENT", help="stop, shortest or random.")],
    episodes: Episodes,
    out: Annotated[Path, typer.Option("--out", metavar="FILE",
                                      help="Where to write the submission (official format).")],
    connectivity: Connectivity = None,
    world: Annotated[
        Path | None, typer.Option(metavar="DIR", help="Built world folder: run the continuous (VLN-CE) "
                                  "baseline on its "
                                  "houses' occupancy maps; --episodes is then a VLN-CE .json.gz file.")
    ] = None,
    seed: Annotated[int, typer.Option(metavar="SEED", help="Seed of the random agent.")] = 0,
) -> None:
    """Run a baseline agent (Anderson et al. 2018; VLN-CE's with --world) and write its submission."""
    from vlnkit.cli import commands

    commands.baseline(agent, episodes, out, connectivity, seed, world=world)


bench_app = typer.Typer(help="Speed measurements.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("env")
def bench_env(
    connectivity: Connectivity = None,
    batch: Annotated[int, typer.Option(metavar="N", help="Agents stepped together.")] = 64,
    steps: Annotated[int, typer.Option(metavar="N", help="Batched steps to time.")] = 20000,
    episode_length: Annotated[
        int, typer.Option(metavar="N", help="Each agent restarts at random every this many steps.")
    ] = 6,
    seed: Annotated[int, typer.Option(metavar="SEED", help="Seed of starts and actions.")] = 0,
    json_out: Annotated[bool, typer.Option(
        "--json", help="Print only one JSON object on stdout (the table goes to stderr).")] = False,
    action_space: Annotated[
        str, typer.Option(metavar="SPACE",
                          help="panoramic (pick a neighbour) or lowlevel (MatterSim's move/turn/tilt).")
    ] = "panoramic",
) -> None:
    """Random-walk workload on the 11 R2R val_unseen scans; prints agent-steps/s."""
    from vlnkit.cli import commands

    commands.bench_env(connectivity, batch, steps, episode_length, seed, json_out, action_space)


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR", help="Folder for the world, submissions, metrics, maps.")
    ] = Path("runs/demo"),
    houses: Annotated[int, typer.Option(metavar="N", help="Houses in the demo world.")] = 16,
    seed: Annotated[int, typer.Option(metavar="SEED", help="Seed of the world and the agents.")] = 0,
    train: Annotated[bool, typer.Option(help="Train and score a follower next to the baselines.")] = True,
    iterations: Annotated[int, typer.Option(metavar="N", help="Training iterations of the follower.")] = 1000,
) -> None:
    """Build a small world, run the baselines, train a follower, score them all, draw maps."""
    from vlnkit.demo import run_demo
    from vlnkit.paths import MAX_HOUSES, MAX_ITERATIONS, check_int, check_output_dir, check_seed
    from vlnkit.training.recipes import WorldFollowerRecipe

    check_int(houses, "--houses", 1, MAX_HOUSES)
    check_int(iterations, "--iterations", 1, MAX_ITERATIONS)
    check_seed(seed)
    check_output_dir(out, "--out")
    run_demo(out, houses=houses, seed=seed, train=train,
             recipe=WorldFollowerRecipe(iterations=iterations, seed=seed))


@app.command()
def regions(
    house_files: Annotated[list[Path], typer.Argument(
        metavar="FILE...",
        help="Matterport3D house_segmentations/{scan}.house files (the scan is the file's stem).")],
    out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                      help="Region folder to write {scan}.json files into.")],
) -> None:
    """Room labels per viewpoint from Matterport .house files, for `vlnkit train --regions`."""
    from vlnkit.cli import commands

    commands.regions(house_files, out)


world_app = typer.Typer(help="Procedural worlds: build them, list what they hold, render views, draw "
                             "floor plans.",
                        no_args_is_help=True)
app.add_typer(world_app, name="world")


@world_app.command("build")
def world_build(
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR",
                           help="Folder to write the world into (rerun the same command to resume).")
    ],
    houses: Annotated[int, typer.Option(metavar="N", help="Number of houses.")] = 20,
    seed: Annotated[int, typer.Option(metavar="SEED",
                                      help="Master seed: the same seed gives the same bytes.")] = 0,
    paths_per_house: Annotated[int, typer.Option(metavar="N",
                                                 help="R2R-style paths sampled per house.")] = 12,
    features: Annotated[
        bool, typer.Option(help="Render the 36 views and encode EfficientNet-Lite0 features (most of "
                                "the build time; --no-features skips them).")
    ] = True,
    goals_per_start: Annotated[int, typer.Option(
        metavar="K", help="Paths in groups of K from one start pose to goals > 6 m apart, so that "
                          "only the instruction tells them apart (--paths-per-house a multiple of K).")] = 1,
) -> None:
    """Build houses, nav-graphs, datasets (R2R, REVERIE, R2R-CE), object boxes and view features.

    Prints the counts as JSON on stdout; progress goes to stderr. Example:
    vlnkit world build --houses 4 --no-features --out /tmp/vlnkit/world
    """
    from vlnkit.cli import commands

    commands.world_build(out, houses, seed, paths_per_house, features, goals_per_start)


@world_app.command("render")
def world_render(
    world: Annotated[Path, typer.Argument(metavar="WORLD", help="A built world folder.")],
    scan: Annotated[str, typer.Option(metavar="SCAN", help="Scan id of the house (see world info).")],
    viewpoint: Annotated[str, typer.Option(
        metavar="VIEWPOINT", help="Viewpoint id to render from (see world info WORLD --scan SCAN).")],
    out: Annotated[Path, typer.Option("--out", metavar="FILE", help="PNG file to write.")],
) -> None:
    """Panorama strip of one viewpoint: RGB, depth and semantics of the 12 level views."""
    from vlnkit.cli import commands

    commands.world_render(world, scan, viewpoint, out)


@world_app.command("map")
def world_map(
    world: Annotated[Path, typer.Argument(metavar="WORLD", help="A built world folder.")],
    scan: Annotated[str, typer.Option(metavar="SCAN", help="Scan id of the house (see world info).")],
    out: Annotated[Path, typer.Option("--out", metavar="FILE", help="PNG file to write.")],
    trajectory: Annotated[
        Path | None, typer.Option(metavar="FILE",
                                  help="A submission file whose trajectory to draw (needs --instr-id).")
    ] = None,
    instr_id: Annotated[str | None, typer.Option(
        metavar="INSTR_ID", help="Which R2R episode of the submission to draw (see world info WORLD "
                                 "--scan SCAN).")] = None,
    storey: Annotated[int, typer.Option(metavar="N", help="Storey to draw (0 is the ground floor).")] = 0,
) -> None:
    """Top-down floor plan: rooms, objects, viewpoints, edges, and a trajectory over its reference path."""
    from vlnkit.cli import commands

    commands.world_map(world, scan, out, trajectory, instr_id, storey)


@world_app.command("info")
def world_info(
    world: Annotated[Path, typer.Argument(metavar="WORLD", help="A built world folder.")],
    scan: Annotated[str | None, typer.Option(
        metavar="SCAN", help="List this scan's viewpoint ids and episode ids instead.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """The world's scans with viewpoint and episode counts; with --scan, its viewpoint and episode ids."""
    from vlnkit.cli import world as world_verbs

    world_verbs.world_info(world, scan, json_out)


from vlnkit.cli.attack import register as register_attack  # noqa: E402 - after the app's own verbs
from vlnkit.cli.llm import register as register_llm  # noqa: E402 - after the app's own verbs
from vlnkit.cli.objects import register as register_objects  # noqa: E402 - after the app's own verbs
from vlnkit.cli.pretrain import register as register_pretrain  # noqa: E402 - after the app's own verbs
from vlnkit.cli.speaker import register as register_speaker  # noqa: E402 - after the app's own verbs
from vlnkit.cli.train import register as register_training  # noqa: E402 - after the app's own verbs
from vlnkit.cli.view import register as register_view  # noqa: E402 - after the app's own verbs

register_training(app)  # "train" (one subcommand per agent) and "eval"
register_speaker(app)  # "speaker train" and "speaker augment"
register_pretrain(app)  # "pretrain transformer"
register_objects(app)  # "objects": which objects an OLC follower's candidates attended to
register_llm(app)  # "llm serve" and "llm eval"
register_attack(app)  # "attack train|eval" and "defend scan|mitigate"
register_view(app)  # "view"


def main() -> None:
    """Console entry point: named vlnkit errors print one line and exit 2, no traceback."""
    try:
        app()
    except VlnkitError as err:
        print(f"vlnkit: error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

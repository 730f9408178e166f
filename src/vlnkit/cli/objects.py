"""``vlnkit objects``: which objects each candidate of an OLC follower attended to, with weights."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def objects(
    checkpoint: Annotated[Path, typer.Argument(
        help="RUN_DIR/checkpoint of a follower trained with --objects-enabled")],
    episodes: Annotated[Path, typer.Option("--episodes", help="Episode file holding the episode")],
    instr_id: Annotated[str, typer.Option("--instr-id", help="The episode's instr_id (e.g. 4332_0)")],
    step: Annotated[int, typer.Option(
        "--step", min=0, help="Step to inspect (greedy actions before it)")] = 0,
    top: Annotated[int, typer.Option("--top", min=1, help="Objects listed per candidate")] = 5,
    connectivity: Annotated[Path | None, typer.Option("--connectivity", help="Connectivity folder")] = None,
    bbox: Annotated[Path | None, typer.Option(
        "--objects", help="REVERIE BBox folder (default: the run's)")] = None,
    png: Annotated[Path | None, typer.Option("--png", help="Also draw the weights over the panorama")] = None,
) -> None:
    """Print, for one episode and step, the objects each candidate attended to and their weights."""
    from vlnkit.agents.objects.inspect import format_report, object_attention, plot_report
    from vlnkit.envs import PanoramicEnv
    from vlnkit.envs.object_instances import PanoramaObjectObservation
    from vlnkit.errors import ConfigError
    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.runs import episodes_at, scenes_at

    policy, _ = load_policy(checkpoint)
    sources = run_sources(checkpoint, DataSources(objects=bbox))
    if sources.objects is None:
        raise ConfigError("vlnkit objects: give --objects BBOX (the run names none)")
    scenes = scenes_at(connectivity)
    chosen = [e for e in episodes_at(episodes, scenes) if e.instr_id == instr_id]
    if not chosen:
        raise ConfigError(f"--instr-id {instr_id!r}: no such episode in {episodes}")
    builders = builders_for(sources)
    panorama = next(b for b in builders if isinstance(b, PanoramaObjectObservation))
    env = PanoramicEnv(scenes, [], 1, scans=[chosen[0].scan], builders=builders)
    reports = object_attention(policy, env, panorama, chosen[0], step, top)
    typer.echo(f"{instr_id} step {step}: {chosen[0].instruction}\n" + format_report(reports))
    if png is not None:
        plot_report(reports, png, f"{instr_id} step {step}")
        typer.echo(f"wrote {png}")


def register(app: typer.Typer) -> None:
    """Add ``objects`` to the main ``vlnkit`` app."""
    app.command(name="objects")(objects)

"""``vlnkit view``: browse submissions' episodes in a local web page, or export it as static files."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vlnkit.evaluation.metrics import SUCCESS_DISTANCE

if TYPE_CHECKING:
    from vlnkit.viewer.site import Site

DEFAULT_PORT = 8765


def view(
    submissions: Annotated[list[Path], typer.Argument(
        metavar="SUBMISSION...", help="Discrete results files [{instr_id, trajectory, (steps)}], shown side "
        "by side; a record's optional 'steps' (one {scores, notes} per trajectory entry) shows per step.")],
    episodes: Annotated[Path, typer.Option(
        "--episodes", metavar="FILE", help="Episode file (R2R_*.json, FGR2R_*.json for sub-instructions, "
        "REVERIE_*.json); with --world, also looked up inside the world.")],
    connectivity: Annotated[Path | None, typer.Option(
        "--connectivity", metavar="DIR", help="Matterport {scan}_connectivity.json folder (default: "
        "$VLNKIT_DATA/mp3d/connectivity).")] = None,
    world: Annotated[Path | None, typer.Option(
        "--world", metavar="DIR", help="A built procedural world: floor plans and rendered panoramas.")
    ] = None,
    objects: Annotated[Path | None, typer.Option(
        "--objects", metavar="DIR", help="REVERIE BBox folder: objects seen per direction (default: the "
        "world's reverie/BBox, or $VLNKIT_DATA/reverie/BBox).")] = None,
    port: Annotated[int, typer.Option(metavar="N", help="Port on 127.0.0.1 (0: a free one).")] = DEFAULT_PORT,
    export: Annotated[Path | None, typer.Option(
        "--export", metavar="DIR", help="Write the pages as static files that open without a server "
        "(DIR/index.html) instead of serving them.")] = None,
    all_instructions: Annotated[bool, typer.Option(
        help="Show every episode; by default, like `vlnkit score`, only path_id_0..2.")] = False,
    success_distance: Annotated[float, typer.Option(help="Success radius in metres (strict <).")
                                ] = SUCCESS_DISTANCE,
    panoramas: Annotated[bool, typer.Option(
        help="Render what the agent saw on procedural worlds (an export renders every visited viewpoint).")
    ] = True,
) -> None:
    """Episode table with per-episode metrics of each submission; episode pages with map, slider, views."""
    from vlnkit.paths import check_distance, check_int, check_output_dir
    from vlnkit.viewer.config import ViewConfig
    from vlnkit.viewer.inputs import open_view
    from vlnkit.viewer.site import Site, export_site

    check_distance(success_distance, "--success-distance")
    check_int(port, "--port", 0, 65535)
    if export is not None:
        check_output_dir(export, "--export")
    else:
        from vlnkit.viewer.server import check_port

        check_port(port)  # before the seconds spent loading and scoring, not after
    config = ViewConfig(all_instructions=all_instructions, success_distance=success_distance,
                        panoramas=panoramas)
    data = open_view(submissions, episodes, connectivity=connectivity, world=world, objects=objects,
                     config=config)
    site = Site(data)
    if export is not None:
        count = export_site(site, export)
        typer.echo(f"wrote {count} files to {export}; open {export / 'index.html'} in a browser")
        return
    serve(site, port)


def serve(site: Site, port: int) -> None:
    """Serve until Ctrl-C, saying where."""
    from vlnkit.viewer.server import make_server, url_of

    server = make_server(site, port)
    runs = ", ".join(r.name for r in site.data.runs)
    typer.echo(f"vlnkit view: {len(site.data.episodes)} episodes of {runs} at {url_of(server)} "
               "(Ctrl-C stops)", err=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


def register(app: typer.Typer) -> None:
    """Add ``view`` to the main ``vlnkit`` app."""
    app.command(name="view")(view)

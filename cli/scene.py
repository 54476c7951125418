"""`goalmotion scene ...`: ingest a mesh into the scene cache, benchmark the real meshes.

With `--json` each command prints exactly one JSON object on stdout (an `error` object when a
scene is refused, exit code 1); progress and messages go to stderr.
"""

import json
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from models.scene.config import SceneConfig
from models.settings import get_settings

app = typer.Typer(no_args_is_help=True, add_completion=False, help=__doc__)
err = Console(stderr=True)


def _config(voxel: float | None) -> SceneConfig:
    return SceneConfig() if voxel is None else SceneConfig(voxel_size_m=voxel)


def _emit(obj: dict, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(obj, default=float) + "\n")
    else:
        out = Console()
        for k, v in obj.items():
            out.print(f"[bold]{k}[/bold]: {v}")


@app.command()
def ingest(
    paths: Annotated[
        list[Path], typer.Argument(help="Mesh file(s) or a zip; several files merge.")
    ],
    up_axis: str = typer.Option("y", "--up-axis", help="'y' or 'z' (Z-up is rotated to +Y)."),
    scale: float = typer.Option(1.0, "--scale", help="Multiply coordinates to get meters."),
    voxel: float = typer.Option(None, "--voxel", help="SDF voxel size in meters."),
    png: bool = typer.Option(False, "--png", help="Write an inspection PNG to artifacts."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Ingest a scene into the cache (or find it there) and report what was computed."""
    from models.scene.cache import SceneCache
    from models.scene.errors import SceneError

    settings = get_settings()
    config = _config(voxel)
    cache = SceneCache.local(settings.cache_dir / "scenes", config)
    try:
        with err.status("ingesting", spinner="dots") if err.is_terminal else nullcontext():
            scene, hit = cache.get_or_build(paths, up_axis=up_axis, scale=scale)
    except SceneError as exc:
        if as_json:
            _emit({"error": exc.to_dict()}, True)
        else:
            err.print(f"[red]refused[/red] ({exc.code}): {exc.detail}")
        raise typer.Exit(1) from None
    meta = scene.meta
    out = {
        "scene_id": scene.key,
        "cache_hit": hit,
        "triangles": meta["triangles"],
        "bounds": meta["bounds"],
        "grid": meta["grid"],
        "floor": meta["floor"],
        "parts": meta["parts"],
        "accuracy": meta["accuracy"],
        "timings": meta["timings"],
        "source": meta["source"],
    }
    if png:
        from bench.scene_render import render_scene_png

        target = settings.artifacts_dir / "scenes" / f"{scene.key[:16]}.png"
        out["png"] = str(render_scene_png(scene.grid, scene.walkable(), target, paths[0].name))
    _emit(out, as_json)


@app.command()
def bench(
    only: Annotated[
        list[str] | None, typer.Option("--only", help="Run meshes whose name contains this.")
    ] = None,
    voxel: float = typer.Option(None, "--voxel", help="SDF voxel size in meters."),
    png: bool = typer.Option(True, "--png/--no-png", help="Write one PNG per mesh."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Benchmark ingest, cache hits, SDF accuracy and queries, A* on the real meshes."""
    from bench.scene import markdown_table, run_bench

    settings = get_settings()
    if not settings.scenes_dir.is_dir():
        err.print(f"[red]no scenes at {settings.scenes_dir}[/red]")
        raise typer.Exit(1)
    png_dir = settings.artifacts_dir / "scenes" if png else None
    result = run_bench(
        settings.scenes_dir,
        _config(voxel),
        png_dir,
        only=only,
        progress=lambda name: err.print(f"bench: {name}") if err.is_terminal else None,
    )
    if as_json:
        _emit(result, True)
    else:
        sys.stdout.write(markdown_table(result) + "\n")


if __name__ == "__main__":
    app()

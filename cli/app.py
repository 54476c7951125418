"""The `goalmotion` command line: one Typer app, one sub-app per noun."""

import typer

from cli import fast_exit
from cli.bench import app as bench_app
from cli.data import app as data_app
from cli.generate import generate
from cli.keys import app as keys_app
from cli.scene import app as scene_app
from cli.serve import serve, worker
from cli.train import app as train_app

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Goal-driven motion synthesis.")
app.add_typer(data_app, name="data", help="Build and describe the motion dataset.")
app.add_typer(scene_app, name="scene", help="Ingest scenes: SDF grids, walkable maps, paths, BPS.")
app.add_typer(train_app, name="train", help="Train the Stage 1 / Stage 2 models.")
app.add_typer(keys_app, name="keys", help="API keys: make one, store its digest.")
app.add_typer(bench_app, name="bench", help="Benchmarks (stage1, pipeline, service).")
app.command("generate")(generate)
app.command("serve")(serve)
app.command("worker")(worker)


def main() -> None:
    """The `goalmotion` script: `app`, and after a command that asked for it and succeeded
    (`goalmotion generate`), the end of the process without the interpreter's teardown
    (`cli/fast_exit.py`). Typer's standalone mode ends every run with `SystemExit`."""
    try:
        app()
    except SystemExit as e:
        if e.code in (0, None) and fast_exit.requested():
            fast_exit.leave(0)
        raise


if __name__ == "__main__":
    main()

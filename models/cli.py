"""The `goalmotion` command line: one Typer app, one sub-app per noun."""

import typer

from models.data.cli import app as data_app

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Goal-driven motion synthesis.")
app.add_typer(data_app, name="data", help="Build and describe the motion dataset.")

if __name__ == "__main__":
    app()

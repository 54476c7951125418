"""The `goalmotion` command line (the script: cli.app:main, over the Typer app cli.app:app):
one Typer sub-app or command per module."""

"""The `goalmotion` command line (cli.app:app): one Typer sub-app or command per module."""

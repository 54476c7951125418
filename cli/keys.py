"""`goalmotion keys new NAME --file F`: make an API key and append its digest to a key file.

The key is printed once, on stdout; the file (`GOALMOTION_API_KEYS_FILE`) holds only its
SHA-256 digest, as `name digest` lines. A running service reads the file at start-up.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False)


@app.command("new")
def new(
    name: Annotated[str, typer.Argument(help="The key's owner name ([A-Za-z0-9_.-], 1-64).")],
    file: Annotated[Path, typer.Option("--file", help="Key file to append to (made if absent).")],
) -> None:
    """Make a key for NAME; prints the key (keep it) and appends its digest line to FILE."""
    from service.auth import KeyConfigError, key_file_line, new_key, read_key_file

    try:
        existing = read_key_file(file) if file.exists() else []
        if any(owner == name for owner, _, _ in existing):
            raise KeyConfigError(f"{name!r} has a key in {file} already; remove its line first")
        key = new_key()
        line = key_file_line(name, key)
    except KeyConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise typer.Exit(2) from None
    file.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(file, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    with os.fdopen(fd, "a") as f:
        f.write(line)
    print(key)
    print(f"added {name!r} to {file}; restart the service to use it", file=sys.stderr)

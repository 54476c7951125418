"""The script's entry point skips the interpreter's teardown only after a command that asked
for it and succeeded; the same command run in-process returns as usual."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

import cli.app
from cli import fast_exit
from models.settings import PROJECT_ROOT


@pytest.fixture
def left(monkeypatch):
    codes: list[int] = []

    def leave(code: int) -> None:
        codes.append(code)
        raise SystemExit(code)

    monkeypatch.setattr(fast_exit, "_requested", False)
    monkeypatch.setattr(fast_exit, "leave", leave)
    return codes


def _command(code: int, ask: bool):
    def run() -> None:
        if ask:
            fast_exit.request()
        raise SystemExit(code)

    return run


@pytest.mark.parametrize(
    ("code", "ask", "expected"), [(0, True, [0]), (0, False, []), (2, True, [])]
)
def test_main_leaves_at_once_only_after_a_successful_command_that_asked(
    monkeypatch, left, code, ask, expected
):
    monkeypatch.setattr(cli.app, "app", _command(code, ask))
    with pytest.raises(SystemExit) as e:
        cli.app.main()
    assert e.value.code == code
    assert left == expected


def test_what_a_command_wrote_and_printed_before_leaving_arrives(tmp_path):
    """`leave` runs in a real process: the buffered stdout (a pipe, block-buffered), a logging
    record and a file written before it are all there, and the exit code is the one given."""
    script = textwrap.dedent(
        """
        import logging, sys
        from cli import fast_exit
        logging.basicConfig(stream=sys.stderr, level=logging.INFO)
        print("x" * 10000, end="")
        print("summary")
        logging.getLogger("t").info("logged")
        open(sys.argv[1], "w").write("written")
        fast_exit.leave(3)
        print("never")
        """
    )
    out = tmp_path / "written.txt"
    p = subprocess.run(
        [sys.executable, "-c", script, str(out)], cwd=PROJECT_ROOT, capture_output=True, text=True
    )
    assert p.returncode == 3
    assert p.stdout.endswith("summary\n") and "never" not in p.stdout
    assert "logged" in p.stderr
    assert out.read_text() == "written"

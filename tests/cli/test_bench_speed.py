"""`goalmotion bench speed`'s options are checked before any episode is built or run."""

import pytest
from typer.testing import CliRunner

from cli.app import app


@pytest.mark.parametrize("configs", ["previous,stage2-4", "new,dance"])
def test_configurations_without_the_defaults_or_unknown_are_refused(configs):
    res = CliRunner().invoke(app, ["bench", "speed", "--configs", configs])
    assert res.exit_code == 2
    assert "--configs" in res.output


def test_a_missing_candidate_checkpoint_is_refused(tmp_path):
    res = CliRunner().invoke(app, ["bench", "speed", "--stage2", str(tmp_path / "none.pt")])
    assert res.exit_code == 2
    assert "no checkpoint" in res.output

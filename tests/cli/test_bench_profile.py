"""`goalmotion bench profile` on the README's living-room reach: the stages' seconds and the
functions that take them."""

import json

import pytest
from typer.testing import CliRunner

from bench.process import SCENES
from cli.app import app
from models.settings import get_settings
from tests.data import needs_body

pytestmark = [
    needs_body,
    pytest.mark.skipif(
        not (get_settings().scenes_dir / SCENES[1][0]).exists(),
        reason="shared/data/scenes is absent",
    ),
]


def test_the_profile_finds_both_stages_under_the_reach():
    res = CliRunner().invoke(
        app, ["bench", "profile", "--rounds", "1", "--sampled", "2", "--top", "60", "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out["seconds"]) == {"stage1", "stage2", "metrics", "total"}
    assert out["seconds"]["total"]["mean"] > out["seconds"]["stage1"]["mean"] > 0
    assert out["samples"] > 50
    inclusive = dict(out["inclusive"])
    assert inclusive["models/pipeline.py:Pipeline.generate"] == pytest.approx(1.0)
    assert inclusive["models/stage1/sampler.py:Stage1Sampler.sample"] > 0.15
    assert inclusive["models/stage2/sampler.py:Stage2Sampler.sample"] > 0.1
    assert not any(name.startswith("cli/") for name in inclusive)  # only under the root
    assert 0.5 < sum(share for _, share in out["self"]) <= 1.01  # (each share rounded)

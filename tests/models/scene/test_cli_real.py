"""`goalmotion scene ingest --json` prints one JSON object (also for refusals), and one real mesh
from ../shared/data ingests (skipped when the data is absent)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.scene import app
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.settings import get_settings


@pytest.fixture()
def isolated_settings(tmp_path, monkeypatch):
    monkeypatch.setenv("GOALMOTION_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("GOALMOTION_ARTIFACTS_DIR", str(tmp_path / "artifacts"))
    get_settings.cache_clear()
    yield tmp_path
    get_settings.cache_clear()


def test_ingest_json_reports_and_hits(isolated_settings, box_file):
    runner = CliRunner()
    first = runner.invoke(app, ["ingest", str(box_file), "--voxel", "0.1", "--json", "--png"])
    assert first.exit_code == 0, first.output
    out = json.loads(first.stdout)
    assert out["cache_hit"] is False and out["triangles"] == 12
    assert out["grid"]["voxel"] == pytest.approx(0.1) and out["floor"]["kind"] == "implicit"
    assert (isolated_settings / "artifacts" / "scenes").is_dir()
    second = json.loads(
        runner.invoke(app, ["ingest", str(box_file), "--voxel", "0.1", "--json"]).stdout
    )
    assert second["cache_hit"] is True and second["scene_id"] == out["scene_id"]


def test_ingest_json_refusal_is_one_json_object(isolated_settings, tmp_path):
    bad = tmp_path / "scene.fbx"
    bad.write_bytes(b"not supported")
    result = CliRunner().invoke(app, ["ingest", str(bad), "--json"])
    assert result.exit_code == 1
    err = json.loads(result.stdout)["error"]
    assert err["code"] == "unsupported_format" and err["status"] == 415


STOOL = "polyhaven_painted_wooden_stool/painted_wooden_stool_1k.gltf"


@pytest.mark.skipif(
    not (get_settings().scenes_dir / STOOL).exists(), reason="shared/data/scenes is absent"
)
def test_real_stool_ingests(tmp_path):
    config = SceneConfig(voxel_size_m=0.04, accuracy_points=2000)
    scene, _ = SceneCache.local(tmp_path, config).get_or_build(get_settings().scenes_dir / STOOL)
    assert scene.meta["triangles"] == 676
    assert scene.floor.kind == "implicit" and abs(scene.floor.y) < 0.01
    seat = np.array([[0.0, 0.56, 0.0]])  # inside the seat board (top at 0.58 m)
    above = np.array([[0.0, 0.75, 0.0]])
    assert scene.sdf_numpy(seat)[0] < 0 < scene.sdf_numpy(above)[0]
    assert scene.meta["accuracy"]["vs_exact_rms_m"] < 0.01
    scene.validate_start((1.0, 0.0))

"""`goalmotion generate`: the goal syntaxes, a goals file, and a climb on the climbing-wall
sample scene from the command line (no start: the start pose comes from the frame-0 holds)."""

import json
import subprocess
import sys

import pytest
import typer

from cli.generate import parse_goal, read_goals_file
from tests.data import needs_body

# hold tops of the climbing wall (models/scene/climbing_wall.py, seed 0)
CLIMB = [
    "left_wrist@0=-0.49,1.57,0.08",
    "right_wrist@0=0.22,1.62,0.08",
    "left_foot@0=-0.45,0.37,0.08",
    "right_foot@0=0.24,0.37,0.08",
    "left_wrist=-0.30,1.92,0.08",
    "right_wrist=0.46,1.92,0.08",
    "left_foot=-0.32,0.64,0.08",
    "right_foot=0.44,0.66,0.08",
]


def test_goal_syntaxes():
    assert parse_goal("right_wrist=0.1,1.2,0.5") == {
        "joint": "right_wrist",
        "position": [0.1, 1.2, 0.5],
        "frame": None,
    }
    assert parse_goal("left_foot@0=1,0,2")["frame"] == 0
    assert parse_goal("left_foot=1,0,2@40") == {
        "joint": "left_foot",
        "position": [1.0, 0.0, 2.0],
        "frame": 40,
    }
    for bad in ("right_wrist", "right_wrist=1,2", "a@1=1,2,3@2", "a@x=1,2,3"):
        with pytest.raises(typer.BadParameter):
            parse_goal(bad)


def test_a_goals_file_is_a_list_or_an_object(tmp_path):
    goals = [{"joint": "pelvis", "position": [0, 0.5, 1]}]
    (tmp_path / "a.json").write_text(json.dumps(goals))
    (tmp_path / "b.json").write_text(json.dumps({"goals": goals}))
    (tmp_path / "c.json").write_text('{"goal": 1}')
    assert read_goals_file(tmp_path / "a.json") == goals == read_goals_file(tmp_path / "b.json")
    with pytest.raises(typer.BadParameter):
        read_goals_file(tmp_path / "c.json")


@needs_body
def test_a_climb_from_the_command_line(tmp_path):
    from models.scene.climbing_wall import climbing_wall

    wall = tmp_path / "wall.glb"
    climbing_wall().export(wall)
    out = tmp_path / "climb.json"
    cmd = [sys.executable, "-m", "cli.app", "generate", "--scene", str(wall), "--task", "climb"]
    for g in CLIMB:
        cmd += ["--goal", g]
    cmd += ["--out", str(out), "--json", "--threads", "2"]
    env = {"GOALMOTION_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**_env(), **env})
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    d = summary["metrics"]["dist_to_goal_m"]
    assert len(d) == 8 and max(d) <= 0.20, d
    motion = json.loads(out.read_text())
    assert [g["frame"] for g in motion["goals"]] == [0] * 4 + [119] * 4
    # a start is refused for a climb, with the reason
    proc = subprocess.run(
        [*cmd, "--start", "0,1,180"], capture_output=True, text=True, timeout=300, env=_env()
    )
    assert proc.returncode == 2 and "frame-0" in proc.stderr


def _env() -> dict:
    import os

    return dict(os.environ)

"""`goalmotion generate`: one two-stage motion from the command line."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from cli import fast_exit
from models.settings import get_settings


def _floats(text: str, n: tuple[int, ...], what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError as e:
        raise typer.BadParameter(f"{what}: expected comma-separated numbers, got {text!r}") from e
    if len(vals) not in n:
        raise typer.BadParameter(f"{what}: expected {' or '.join(map(str, n))} numbers")
    return vals


def parse_goal(text: str) -> dict:
    """`JOINT=X,Y,Z`, `JOINT=X,Y,Z@FRAME` or `JOINT@FRAME=X,Y,Z` -> a goal object."""
    if "=" not in text:
        raise typer.BadParameter(f"--goal {text!r}: expected JOINT[@FRAME]=X,Y,Z[@FRAME]")
    joint, rest = text.split("=", 1)
    frame = None
    for part in (joint, rest):
        if "@" in part:
            if frame is not None:
                raise typer.BadParameter(f"--goal {text!r}: two frames")
            head, f = part.split("@", 1)
            try:
                frame = int(f)
            except ValueError as e:
                raise typer.BadParameter(f"--goal {text!r}: frame {f!r} is not an integer") from e
            joint, rest = (head, rest) if part is joint else (joint, head)
    return {"joint": joint.strip(), "position": _floats(rest, (3,), "--goal"), "frame": frame}


def read_goals_file(path: Path) -> list[dict]:
    """A goals JSON file: a list of goal objects ({joint, position, frame}) or {"goals": [...]}."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise typer.BadParameter(f"--goals {path}: {e}") from e
    goals = data.get("goals") if isinstance(data, dict) else data
    if not isinstance(goals, list):
        raise typer.BadParameter(f"--goals {path}: expected a list of goals or {{'goals': [...]}}")
    return goals


def generate(
    scene: Annotated[Path, typer.Option(help="Scene mesh (glb, gltf, obj, ply, zip...).")],
    out: Annotated[Path, typer.Option(help="Motion JSON to write.")],
    goal: Annotated[
        list[str] | None,
        typer.Option(help="JOINT=X,Y,Z, JOINT=X,Y,Z@FRAME or JOINT@FRAME=X,Y,Z (repeatable)."),
    ] = None,
    goals_file: Annotated[
        Path | None,
        typer.Option("--goals", help="JSON file of goals ({joint, position, frame} objects)."),
    ] = None,
    start: Annotated[
        str | None, typer.Option(help="X,Z,YAW_DEG on the floor (every task but climb).")
    ] = None,
    task: str = "reach",
    frames: int = 120,
    samples: int = 1,
    seed: int = 0,
    height: Annotated[float, typer.Option(help="Body height (m).")] = 1.70,
    up_axis: Annotated[str, typer.Option(help="y or z (the mesh's up axis).")] = "y",
    steps: Annotated[
        int | None, typer.Option(help="Stage 1 denoising steps (default: the task's).")
    ] = None,
    bvh: Annotated[Path | None, typer.Option(help="Also write a BVH.")] = None,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 2,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Synthesize a motion in a scene; prints its metrics and per-stage seconds."""
    from models.startup import loaded_once

    with loaded_once():  # torch and the pipeline's modules: kept to the exit, not collected
        from models.pipeline import Pipeline
        from models.request import JobRequest, PipelineError
        from models.scene.cache import SceneCache
        from models.scene.config import SceneConfig
        from models.scene.errors import SceneError

    t0 = time.perf_counter()
    s = get_settings()
    start_spec = None
    if start is not None:
        x, z, yaw = _floats(start, (3,), "--start")
        start_spec = {"position": [x, z], "facing_deg": yaw}
    goals = [parse_goal(g) for g in goal or []]
    if goals_file is not None:
        goals += read_goals_file(goals_file)
    if not goals:
        raise typer.BadParameter("give goals with --goal or --goals")
    options = {} if steps is None else {"stage1_steps": steps}
    try:
        req = JobRequest(
            task=task,
            start=start_spec,
            goals=goals,
            frames=frames,
            samples=samples,
            seed=seed,
            body={"height_m": height},
            options=options,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise typer.Exit(2) from e
    try:
        cache = SceneCache.local(s.cache_dir / "scenes", SceneConfig())
        sc, hit = cache.get_or_build(scene, up_axis=up_axis)
        t_scene = time.perf_counter() - t0
        with loaded_once():
            pipe = Pipeline.load(s, threads=threads)
        t_load = time.perf_counter() - t0 - t_scene
        result = pipe.generate(sc, req)
    except (SceneError, PipelineError) as e:
        print(f"error: {e.detail}", file=sys.stderr)
        raise typer.Exit(2) from e
    motion = result.motions[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result.motions[0] if samples == 1 else result.motions))
    if bvh is not None:
        from models.export import motion_to_bvh  # scipy's rotations: 0.3 s of imports

        bvh.write_text(motion_to_bvh(motion))
    summary = {
        "metrics": motion["metrics"],
        "seconds": {**result.seconds, "scene": round(t_scene, 3), "load_models": round(t_load, 3)},
        "scene_cache_hit": hit,
        "out": str(out),
    }
    if as_json:
        print(json.dumps(summary))
    else:
        m = motion["metrics"]
        print(
            f"wrote {out}: goal distance {m['dist_to_goal_m']} m, max penetration "
            f"{m['max_penetration_m']} m, collision frames {m['collision_frame_ratio']}, "
            f"foot skating {m['foot_skating_ratio']}; seconds {summary['seconds']}"
        )
    fast_exit.request()  # its files are written: the process may end without the teardown

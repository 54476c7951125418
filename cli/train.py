"""`goalmotion train stage1 | stage2`: train a model and write its checkpoint + JSON card."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from models.settings import get_settings

app = typer.Typer(no_args_is_help=True, add_completion=False)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@app.command("stage1")
def stage1(
    task: Annotated[str, typer.Option(help="Key-joint set (DESIGN.md).")] = "reach",
    minutes: Annotated[float, typer.Option(help="Wall-clock budget of the denoiser.")] = 70.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
    init: Annotated[
        Path | None, typer.Option(help="climb: the contact checkpoint it is fine-tuned from.")
    ] = None,
    base: Annotated[
        int, typer.Option(help="reach / contact: the U-Net's base width (sit, climb: 32).")
    ] = 32,
) -> None:
    """Train the Stage 1 key-joint denoiser + box MLP on clutter episodes (climb: fine-tune
    the contact model on the climbing takes)."""
    from models.body import load_body
    from models.data.build import build
    from models.stage1.train import train_stage1

    if task not in ("reach", "contact", "climb", "sit"):
        raise typer.BadParameter(f"unknown task {task!r}", param_hint="--task")
    if task in ("climb", "sit") and base != 32:
        raise typer.BadParameter(f"{task} trains at base 32 only", param_hint="--base")
    import torch

    torch.set_num_threads(threads)
    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    if task == "climb":
        from models.stage1.train_windows import train_stage1_climb

        init = init or s.checkpoint_dir / "stage1_contact.pt"
        card = train_stage1_climb(data, init, minutes, steps, batch, seed, out=out, log=_log)
        print(json.dumps(card))
        return
    if task == "sit":
        from models.stage1.train_windows import train_stage1_sit

        card = train_stage1_sit(
            data, load_body(s.body_dir), minutes, steps, batch, seed, out=out, log=_log
        )
        print(json.dumps(card))
        return
    card = train_stage1(
        data,
        load_body(s.body_dir),
        s.cache_dir,
        task,
        minutes,
        steps,
        batch,
        seed,
        out=out,
        log=_log,
        base=base,
    )
    print(json.dumps(card))


@app.command("stage1-distill")
def stage1_distill(
    task: Annotated[str, typer.Option(help="The teacher's task (its checkpoint).")] = "reach",
    student_steps: Annotated[int, typer.Option(help="DDIM steps of the student.")] = 8,
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 60.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
) -> None:
    """Distill a Stage 1 checkpoint to half its DDIM steps (progressive distillation: one
    student step learns two teacher steps, models/stage1/distill.py)."""
    import torch

    from models.body import load_body
    from models.data.build import build
    from models.stage1.checkpoint import stage1_path
    from models.stage1.distill import distill_stage1

    torch.set_num_threads(threads)
    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    card = distill_stage1(
        data,
        load_body(s.body_dir),
        s.cache_dir,
        stage1_path(task, s.checkpoint_dir),
        student_steps,
        minutes,
        steps,
        batch,
        seed,
        out=out,
        log=_log,
    )
    print(json.dumps(card))


@app.command("stage1-narrow")
def stage1_narrow(
    task: Annotated[str, typer.Option(help="The teacher's task (its checkpoint).")] = "reach",
    base: Annotated[int, typer.Option(help="The student U-Net's base width.")] = 16,
    grid_steps: Annotated[
        int, typer.Option(help="The DDIM grid whose timesteps get half the samples.")
    ] = 6,
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 60.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
) -> None:
    """Distill a Stage 1 checkpoint into a narrower U-Net (knowledge distillation: the
    student learns the teacher's x_0, models/stage1/distill.py)."""
    import torch

    from models.body import load_body
    from models.data.build import build
    from models.stage1.checkpoint import stage1_path
    from models.stage1.distill import distill_width

    if task != "reach":
        raise typer.BadParameter("only reach trains on the path episodes", param_hint="--task")
    torch.set_num_threads(threads)
    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    card = distill_width(
        data,
        load_body(s.body_dir),
        s.cache_dir,
        stage1_path(task, s.checkpoint_dir),
        base,
        grid_steps,
        max_minutes=minutes,
        max_steps=steps,
        batch=batch,
        seed=seed,
        out=out,
        log=_log,
    )
    print(json.dumps(card))


@app.command("stage2-distill")
def stage2_distill(
    student_steps: Annotated[int, typer.Option(help="DDIM steps of the student.")] = 4,
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 60.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
) -> None:
    """Distill the Stage 2 checkpoint to `student_steps` DDIM steps (progressive
    distillation: one student step learns two teacher steps, models/stage2/distill.py)."""
    import torch

    from models.data.build import build
    from models.stage2.checkpoint import stage2_path
    from models.stage2.distill import distill_stage2

    torch.set_num_threads(threads)
    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    card = distill_stage2(
        data,
        stage2_path(s.checkpoint_dir),
        student_steps,
        minutes,
        steps,
        batch,
        seed,
        out=out,
        log=_log,
    )
    print(json.dumps(card))


@app.command("stage2")
def stage2(
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 70.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
    resume: Annotated[Path | None, typer.Option(help="Continue from this checkpoint.")] = None,
    contacts: Annotated[
        bool, typer.Option(help="Foot-contact channels (off: the ablation).")
    ] = True,
    lambda_key: Annotated[float, typer.Option(help="Weight of the key-joint FK loss.")] = 1.0,
) -> None:
    """Train the Stage 2 full-body denoiser on captured windows."""
    import torch

    from models.data.build import build
    from models.stage2.train import train_stage2

    torch.set_num_threads(threads)
    s = get_settings()
    card = train_stage2(
        build(s.mocap_dir, s.cache_dir),
        minutes,
        steps,
        batch,
        seed,
        out=out,
        resume=resume,
        contacts=contacts,
        lambda_key=lambda_key,
        log=_log,
    )
    print(json.dumps(card))


@app.command("start-pose")
def start_pose() -> None:
    """Pick the default standing start pose from the data (models/checkpoints/start_pose.json)."""
    from models.data.build import build
    from models.startpose import START_POSE_PATH, compute_start_pose

    s = get_settings()
    pose = compute_start_pose(build(s.mocap_dir, s.cache_dir))
    START_POSE_PATH.parent.mkdir(parents=True, exist_ok=True)
    START_POSE_PATH.write_text(json.dumps(pose) + "\n")
    print(json.dumps(pose["source"]))


@app.command("climb-poses")
def climb_poses() -> None:
    """The climb task's start-pose library: captured poses holding on with all four limbs
    (models/checkpoints/climb_poses.npz)."""
    from models.climb_start import CLIMB_POSES_PATH, compute_climb_poses, save_climb_poses
    from models.data.build import build
    from models.startpose import START_POSE_PATH, load_start_pose

    s = get_settings()
    standing = load_start_pose(START_POSE_PATH)["rotations_6d"]
    poses = compute_climb_poses(build(s.mocap_dir, s.cache_dir), standing)
    path = save_climb_poses(poses, CLIMB_POSES_PATH)
    print(json.dumps({"path": str(path), "poses": len(poses["rot6d"])}))


@app.command("motion-encoder")
def motion_encoder(
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 20.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 20000,
    batch: int = 64,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
) -> None:
    """Train the benchmark's FID feature extractor (models/checkpoints/motion_encoder.pt)."""
    import torch

    from models.data.build import build
    from models.fid.train import train_motion_encoder

    torch.set_num_threads(threads)
    s = get_settings()
    card = train_motion_encoder(
        build(s.mocap_dir, s.cache_dir), minutes, steps, batch, seed, out=out, log=_log
    )
    print(json.dumps(card))


@app.command("stage2-narrow")
def stage2_narrow(
    base: Annotated[int, typer.Option(help="The student U-Net's base width.")] = 24,
    grid_steps: Annotated[
        int, typer.Option(help="The DDIM grid whose timesteps get half the samples.")
    ] = 10,
    minutes: Annotated[float, typer.Option(help="Wall-clock budget.")] = 60.0,
    steps: Annotated[int, typer.Option(help="Step cap.")] = 30000,
    batch: int = 32,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch CPU threads.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Checkpoint path.")] = None,
) -> None:
    """Distill the Stage 2 checkpoint into a narrower U-Net (knowledge distillation: the
    student learns the teacher's x_0, models/stage2/distill.py)."""
    import torch

    from models.data.build import build
    from models.stage2.checkpoint import stage2_path
    from models.stage2.distill import distill_width

    torch.set_num_threads(threads)
    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    card = distill_width(
        data,
        stage2_path(s.checkpoint_dir),
        base,
        grid_steps,
        max_minutes=minutes,
        max_steps=steps,
        batch=batch,
        seed=seed,
        out=out,
        log=_log,
    )
    print(json.dumps(card))

"""`goalmotion bench stage2`: Stage 2 alone, conditioned on the *captured* key joints.

Test-split windows (4 s, no mirroring, evenly spaced), the reach key joints (pelvis, right
wrist) of the captured motion as the condition and its first frame as the start pose, one
sample each (DDIM, seeded by the window). Figures: key-joint tracking (mean wrist / pelvis
distance between FK of the output and the condition), MJPE against the captured motion, foot
skating (models/metrics.py), mean joint acceleration (jitter), seconds per sample.
Rows: per checkpoint, without and with the key-joint projection.
This also makes the contact-channel ablation (`--ablation`): the run-1 model (with contacts)
against the same recipe trained without them, same steps.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from models.data.build import MotionData
from models.data.windows import WindowSampler
from models.kinematics import fk
from models.metrics import foot_skating_ratio, mean_acceleration
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.stage1.keyjoints import key_joint_features
from models.stage2.checkpoint import load_stage2
from models.stage2.projection import ProjectionConfig
from models.stage2.sampler import Stage2Sampler
from models.tasks import ALL_KEY_JOINTS, TASK_KEY_JOINTS


def test_windows(data: MotionData, n: int) -> dict:
    sampler = WindowSampler(data, "test", mirror_prob=0.0)
    rows = np.linspace(0, len(sampler) - 1, min(n, len(sampler))).round().astype(int)
    return sampler.batch(rows)


def evaluate(
    model_path: Path,
    windows: dict,
    projection: ProjectionConfig | None,
    steps: int = 10,
    task: str = "reach",
) -> dict:
    model = load_stage2(model_path)
    sampler = Stage2Sampler(model)
    joints = TASK_KEY_JOINTS[task]
    mask = torch.tensor([float(j in joints) for j in ALL_KEY_JOINTS])
    res: dict[str, list[float]] = {
        "wrist_m": [],
        "pelvis_m": [],
        "mjpe_m": [],
        "skating": [],
        "accel_mps2": [],
    }
    secs = []
    for i in range(windows["root"].shape[0]):
        rot6d, root = windows["rot6d"][i].float(), windows["root"][i].float()
        off = windows["offsets"][i].float()
        pos, grot = fk(sixd_to_matrix(rot6d), root, off)
        kf = key_joint_features(pos[None], grot[None], ALL_KEY_JOINTS)
        t0 = time.perf_counter()
        out = sampler.sample(
            windows["shape"][i],
            off,
            pos.shape[0],
            kf,
            mask,
            1,
            steps,
            seed=i,
            projection=projection,
            start=(rot6d[0], root[0]),
        )
        secs.append(time.perf_counter() - t0)
        p_hat, _ = fk(sixd_to_matrix(out.rot6d[0]), out.root[0], off)
        d = (p_hat - pos).norm(dim=-1)
        res["wrist_m"].append(float(d[:, JOINT_INDEX["right_wrist"]].mean()))
        res["pelvis_m"].append(float(d[:, JOINT_INDEX["pelvis"]].mean()))
        res["mjpe_m"].append(float(d.mean()))
        res["skating"].append(foot_skating_ratio(p_hat.numpy(), 0.0))
        res["accel_mps2"].append(mean_acceleration(p_hat))
    row = {k: round(float(np.mean(v)), 4) for k, v in res.items()}
    row["seconds_per_sample"] = round(float(np.mean(secs)), 3)
    return row


def captured_skating(windows: dict) -> float:
    return round(
        float(np.mean([foot_skating_ratio(p.numpy(), 0.0) for p in windows["positions"]])), 4
    )


def run_bench(
    data: MotionData,
    checkpoints: dict[str, Path],
    n_windows: int = 50,
    steps: int = 10,
    threads: int = 2,
    log=print,
) -> dict:
    torch.set_num_threads(threads)
    windows = test_windows(data, n_windows)
    acc = float(np.mean([mean_acceleration(p) for p in windows["positions"]]))
    rows = [
        {
            "model": "captured motion",
            "projection": False,
            "wrist_m": 0.0,
            "pelvis_m": 0.0,
            "mjpe_m": 0.0,
            "skating": captured_skating(windows),
            "accel_mps2": round(acc, 2),
        }
    ]
    for name, path in checkpoints.items():
        for proj in (None, ProjectionConfig()):
            row = {
                "model": name,
                "projection": proj is not None,
                **evaluate(path, windows, proj, steps),
            }
            rows.append(row)
            log(row)
    return {"windows": windows["root"].shape[0], "steps": steps, "threads": threads, "rows": rows}


def ablation_figure(result: dict, path: Path) -> Path:
    """Bars of wrist tracking, MJPE and foot skating per model and projection setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    labels = [r["model"] + (" + proj." if r["projection"] else "") for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, key, title in zip(
        axes,
        ("wrist_m", "mjpe_m", "skating"),
        ("wrist tracking error (m)", "MJPE vs captured (m)", "foot-skating ratio"),
        strict=True,
    ):
        vals = [r[key] for r in rows]
        ax.barh(range(len(rows)), vals, color=["0.6" if r["projection"] else "C0" for r in rows])
        ax.set_yticks(range(len(rows)), labels if ax is axes[0] else [""] * len(rows))
        ax.invert_yaxis()
        ax.set_title(title)
        for y, v in enumerate(vals):
            ax.text(v, y, f" {v:.3f}", va="center", fontsize=8)
    fig.suptitle(
        f"Stage 2 on {result['windows']} test windows, captured reach key joints "
        f"(DDIM-{result['steps']})"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

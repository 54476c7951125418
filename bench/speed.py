"""`goalmotion bench speed`: sampler configurations side by side, in one run, on one machine.

The same episodes (the first `clutter` of the paper benchmark's reach-random set and the first
`real` of its reach-real set, `bench.paper`) go through each configuration of `CONFIGS` with
the same seeds; every motion is scored as the paper benchmark scores it (`bench.paper.score`:
the motion JSON's skinned metrics, success, acceleration) and the set's FID is taken against
its captured motion in the motion encoder's latent space (reach-random only: reach-real has no
captured motion). Seconds are the pipeline's own per-stage figures (Stage 1, Stage 2, metrics)
for one returned motion, so ratios between rows are measured in the same process.

`NEW` is the service's defaults (the full reach model at its task default of DDIM-6),
`PREVIOUS` the defaults before (DDIM-8), `DISTILLED` the reach model distilled to 8 DDIM
steps (`models/stage1/distill.py`): what distillation buys over the full model there;
`STAGE2_4` Stage 2 at DDIM-4 (what fewer Stage 2 steps cost in FID).

`samples`: the new default asked for 1 and for `SAMPLES` motions per request on the first
episodes (Stage 1 draws max(samples, best_of) either way; Stage 2 and the metrics run on each
returned motion in one batch).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from bench.paper import (
    PAPER_OPTIONS,
    FidSpace,
    aggregate,
    clutter_set,
    positions,
    real_set,
    run_learned,
    score,
)
from models.body import BodyModel
from models.data.build import MotionData
from models.environment import SceneEnvironment
from models.pipeline import Pipeline
from models.training import git_commit

NEW = "default (DDIM-6 / DDIM-10)"
PREVIOUS = "previous default (DDIM-8 / DDIM-10)"
DISTILLED = "distilled Stage 1 at DDIM-8"
STAGE2_4 = "Stage 2 at DDIM-4"
PAPER = "paper config (DDPM-100 both stages, 1 draw)"
CONFIGS: dict[str, dict] = {  # name -> request options
    NEW: {},
    PREVIOUS: {"stage1_steps": 8},
    # stage1_reach_ddim8.pt (`goalmotion train stage1-distill`)
    DISTILLED: {"stage1_steps": 8, "distilled": True},
    STAGE2_4: {"stage2_steps": 4},
    PAPER: PAPER_OPTIONS,
}
SAMPLES = 4
STAGES = ("stage1", "stage2", "metrics", "total")


def run_speed_bench(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    clutter: int = 40,
    real: int = 20,
    paper: int = 10,
    samples_episodes: int = 10,
    threads: int = 2,
    configs: dict[str, dict] | None = None,
    log=print,
) -> dict:
    from models.fid.train import load_motion_encoder

    t_all = time.perf_counter()
    torch.set_num_threads(threads)
    configs = configs or CONFIGS
    pipe = Pipeline.load(threads=threads)
    fid = FidSpace(load_motion_encoder(), data)
    sets = {"reach-random": clutter_set("reach-random", data, body, cache_dir, clutter)}
    sets["reach-real"] = real_set(pipe, real, log)
    for eps in sets.values():
        for ep in eps:  # the SDF grid and planners, built before timing
            if not isinstance(ep.env, SceneEnvironment):
                _ = ep.env.planner, ep.env.walkable
    out: dict = {"commit": git_commit(), "threads": threads, "sets": {}}
    for name, eps in sets.items():
        captured = None
        if eps and eps[0].gt_positions is not None:
            captured = fid.embed(np.stack([ep.gt_positions for ep in eps]))
        rows = []
        for cfg, options in configs.items():
            use = eps[:paper] if options is PAPER_OPTIONS else eps
            scored, pos = [], []
            for ep in use:
                s = run_learned(pipe, ep, options, ep.index)[0]
                p = positions(s, ep.prep.offsets)
                scored.append(score(ep, body, s, p))
                pos.append(p.astype(np.float32))
            feats = fid.embed(np.stack(pos))
            cap = None if captured is None else captured[: len(use)]
            row = {"config": cfg, "options": options, **aggregate(scored, feats, fid, cap)}
            if len(use) < len(eps):  # the new default on the same (fewer) episodes
                row["new_default_on_these"] = _same_episodes(rows, len(use))
            rows.append(row | {"_rows": scored})
            log(f"{name} {cfg}: {_brief(row)}")
        out["sets"][name] = {"episodes": len(eps), "rows": [_public(r) for r in rows]}
        out["sets"][name]["ratios"] = _ratios(rows)
    if samples_episodes > 0:
        out["samples"] = _samples(pipe, sets["reach-random"][:samples_episodes], log)
    out["seconds"] = round(time.perf_counter() - t_all, 1)
    return out


def _same_episodes(rows: list[dict], n: int) -> dict:
    first = next(r for r in rows if r["config"] == NEW)
    sub = aggregate(first["_rows"][:n])
    return {k: sub[k] for k in ("success_pct", "goal_cm", "seconds_total")}


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def _brief(row: dict) -> dict:
    keys = ("episodes", "success_pct", "fid", "accel_mps2", "goal_cm", "seconds_total")
    return {k: row.get(k) for k in keys}


def _ratios(rows: list[dict]) -> dict:
    """Seconds of every row over the new default's (per stage), on the row's own episodes."""
    new = next(r for r in rows if r["config"] == NEW)
    out = {}
    for r in rows:
        n = r["episodes"]
        base = aggregate(new["_rows"][:n])
        out[r["config"]] = {
            k: round(r[f"seconds_{k}"] / max(base[f"seconds_{k}"], 1e-9), 2) for k in STAGES
        }
    return out


def _samples(pipe: Pipeline, eps: list, log) -> dict:
    """Seconds per request for 1 and for SAMPLES returned motions (the new default)."""
    out = {}
    for n in (1, SAMPLES):
        secs = [run_learned(pipe, ep, CONFIGS[NEW], ep.index, samples=n)[0].seconds for ep in eps]
        out[str(n)] = {k: round(float(np.mean([s[k] for s in secs])), 3) for k in STAGES}
    out["ratio"] = round(out[str(SAMPLES)]["total"] / out["1"]["total"], 2)
    log(f"samples: {out}")
    return out

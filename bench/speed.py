"""`goalmotion bench speed`: sampler configurations side by side, in one run, on one machine.

The same episodes (the first `clutter` of the paper benchmark's reach-random set and the first
`real` of its reach-real set, `bench.paper`) go through each configuration with the same seeds;
every motion is scored as the paper benchmark scores it (`bench.paper.score`: the motion JSON's
skinned metrics, success, acceleration) and the set's FID is taken against its captured motion
in the motion encoder's latent space (reach-random only: reach-real has no captured motion).
Seconds are the pipeline's own per-stage figures (Stage 1, Stage 2, metrics) for one returned
motion. Each episode runs through every configuration before the next episode, in an order that
turns by one from episode to episode, so the machine's drift falls on every row alike and ratios
between rows are measured in the same process.

`seeds` > 1 runs every episode at `seeds` sampling seeds (the episode's index + 1000 k): a set of
70 episodes moves by ~4 success points with the seed alone, so a configuration is judged
against the defaults on the same (episode, seed) pairs: the difference in success points with
a 95 % interval from a bootstrap over episodes (`paired`), and the pairs only one of the two
gets right.

Configurations (`CONFIGS`, by key): `new` the service's defaults (the full reach model at its
task default of DDIM-6), `previous` the defaults before (DDIM-8), `distilled` the reach model
distilled to 8 DDIM steps (`models/stage1/distill.py`), `stage2-4` / `stage2-6` / `stage2-8`
Stage 2 at DDIM-4 / DDIM-6 / DDIM-8, `best-of-3` three Stage 1 draws instead of four,
`control-constant` Stage 1's guidance gradient through the base U-Net only (the ControlNet
branch's residuals constant to the backward pass), `dpmpp` DPM-Solver++(2M) in both stages at
the default steps, `stage2-dpmpp-6` / `stage2-dpmpp-8` Stage 2 at DPM-Solver++(2M)-6 / -8
(Stage 1 DDIM-6), `paper` the paper's configuration (DDPM-100, one draw; on the first `paper`
episodes); without `configs`, `DEFAULT_KEYS`. `candidates` add rows that run the defaults
with another checkpoint in place of the committed one (a reach Stage 1 or a Stage 2: a student
of `goalmotion train stage1-narrow | stage2-narrow`, say).

`samples`: the new default asked for 1 and for `SAMPLES` motions per request on the first
episodes (Stage 1 draws max(samples, best_of) either way; Stage 2 and the metrics run on each
returned motion in one batch).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bench import metrics as M
from bench.paper import (
    PAPER_OPTIONS,
    Episode,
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
from models.pipeline import LazyStage1, Pipeline
from models.stage2.checkpoint import load_stage2
from models.stage2.sampler import Stage2Sampler
from models.training import git_commit

NEW = "new"
PAPER = "paper"
LABELS = {
    NEW: "default (DDIM-6 / DDIM-10)",
    "previous": "previous default (DDIM-8 / DDIM-10)",
    "distilled": "distilled Stage 1 at DDIM-8",
    "stage2-4": "Stage 2 at DDIM-4",
    "stage2-6": "Stage 2 at DDIM-6",
    "stage2-8": "Stage 2 at DDIM-8",
    "best-of-3": "best of 3 Stage 1 draws",
    "control-constant": "guidance gradient through the base U-Net only",
    "dpmpp": "DPM-Solver++(2M) 6 / 10 (both stages)",
    "stage2-dpmpp-6": "Stage 2 at DPM-Solver++(2M)-6",
    "stage2-dpmpp-8": "Stage 2 at DPM-Solver++(2M)-8",
    PAPER: "paper config (DDPM-100 both stages, 1 draw)",
}
CONFIGS: dict[str, dict] = {  # key -> request options
    NEW: {},
    "previous": {"stage1_steps": 8},
    # stage1_reach_ddim8.pt (`goalmotion train stage1-distill`)
    "distilled": {"stage1_steps": 8, "distilled": True},
    "stage2-4": {"stage2_steps": 4},
    "stage2-6": {"stage2_steps": 6},
    "stage2-8": {"stage2_steps": 8},
    "best-of-3": {"best_of": 3},
    "control-constant": {"guidance": {"control_gradient": False}},
    "dpmpp": {"sampler": "dpmpp"},
    "stage2-dpmpp-6": {"stage2_sampler": "dpmpp", "stage2_steps": 6},
    "stage2-dpmpp-8": {"stage2_sampler": "dpmpp", "stage2_steps": 8},
    PAPER: PAPER_OPTIONS,
}
DEFAULT_KEYS = (NEW, "previous", "distilled", "stage2-4", PAPER)  # without --configs
SAMPLES = 4
STAGES = ("stage1", "stage2", "metrics", "total")
SEED_STRIDE = 1000  # seed k of an episode: its index + k * SEED_STRIDE
BOOTSTRAP = 2000  # resamples of the episodes for the paired interval


@dataclass(frozen=True)
class Candidate:
    """The defaults with another checkpoint: `stage` 1 (reach) or 2, from `path`."""

    stage: int
    path: Path

    @property
    def key(self) -> str:
        return f"stage{self.stage}:{self.path.stem}"

    def pipeline(self, pipe: Pipeline) -> Pipeline:
        out = copy.copy(pipe)
        if self.stage == 1:
            out.stage1 = LazyStage1({"reach": self.path})
        else:
            out.stage2 = Stage2Sampler(load_stage2(self.path))
        return out


@dataclass
class Row:
    key: str
    label: str
    options: dict
    pipe: Pipeline
    episodes: int  # the first this many of the set
    scored: list[dict] = field(default_factory=list)  # (episode, seed) order
    pos: list[np.ndarray] = field(default_factory=list)


def run_speed_bench(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    clutter: int = 40,
    real: int = 20,
    paper: int = 10,
    samples_episodes: int = 10,
    threads: int = 2,
    configs: tuple[str, ...] | None = None,
    candidates: tuple[Candidate, ...] = (),
    seeds: int = 1,
    log=print,
) -> dict:
    from models.fid.train import load_motion_encoder

    t_all = time.perf_counter()
    torch.set_num_threads(threads)
    keys = configs or DEFAULT_KEYS
    unknown = [k for k in keys if k not in CONFIGS]
    if unknown or NEW not in keys:
        raise ValueError(f"configurations must include {NEW!r}, from {sorted(CONFIGS)}: {unknown}")
    pipe = Pipeline.load(threads=threads)
    fid = FidSpace(load_motion_encoder(), data)
    sets = {}
    if clutter > 0:
        sets["reach-random"] = clutter_set("reach-random", data, body, cache_dir, clutter)
    if real > 0:
        sets["reach-real"] = real_set(pipe, real, log)
    for eps in sets.values():
        for ep in eps:  # the SDF grid and planners, built before timing
            if not isinstance(ep.env, SceneEnvironment):
                _ = ep.env.planner, ep.env.walkable
    variants = [(c.key, c.key, {}, c.pipeline(pipe)) for c in candidates]
    out: dict = {"commit": git_commit(), "threads": threads, "seeds": seeds, "sets": {}}
    for name, eps in sets.items():
        rows = [
            Row(k, LABELS[k], CONFIGS[k], pipe, paper if k == PAPER else len(eps)) for k in keys
        ]
        rows += [Row(k, label, opt, p, len(eps)) for k, label, opt, p in variants]
        run_interleaved(eps, rows, body, seeds)
        out["sets"][name] = set_table(eps, rows, fid, seeds)
        for r in out["sets"][name]["rows"]:
            log(f"{name} {r['config']}: {_brief(r)}")
    if samples_episodes > 0 and "reach-random" in sets:
        out["samples"] = _samples(pipe, sets["reach-random"][:samples_episodes], log)
    out["seconds"] = round(time.perf_counter() - t_all, 1)
    return out


def run_interleaved(eps: list[Episode], rows: list[Row], body: BodyModel, seeds: int) -> None:
    """Every (episode, seed) through every row that covers the episode, the rows' order turned
    by one from one pair to the next."""
    turn = 0
    for i, ep in enumerate(eps):
        for k in range(seeds):
            these = [r for r in rows if i < r.episodes]
            turn += 1
            for r in these[turn % len(these) :] + these[: turn % len(these)]:
                s = run_learned(r.pipe, ep, r.options, ep.index + k * SEED_STRIDE)[0]
                p = positions(s, ep.prep.offsets)
                r.scored.append(score(ep, body, s, p) | {"episode": i, "seed_k": k})
                r.pos.append(p.astype(np.float32))


def set_table(eps: list[Episode], rows: list[Row], fid: FidSpace, seeds: int) -> dict:
    """Each row aggregated over its (episode, seed) pairs, the paired comparison with the
    defaults on the same pairs and every stage's seconds over the defaults'."""
    captured = None
    if eps and eps[0].gt_positions is not None:
        captured = fid.embed(np.stack([ep.gt_positions for ep in eps]))
    new = next(r for r in rows if r.key == NEW)
    table = []
    for r in rows:
        cap = None if captured is None else np.repeat(captured[: r.episodes], seeds, axis=0)
        figures = figures_of(r, r.episodes)
        row = {"config": r.label, "key": r.key, "options": r.options}
        feats = fid.embed(np.stack(r.pos))
        row |= aggregate(figures, feats, fid, cap)
        row |= {"episodes": r.episodes, "motions": len(figures)}
        row["success_by_seed"] = [
            round(100 * float(np.mean([x["success"] for x in r.scored if x["seed_k"] == k])), 1)
            for k in range(seeds)
        ]
        row["failed"] = [[x["episode"], x["seed_k"]] for x in r.scored if not x["success"]]
        if cap is not None and seeds > 1:  # the FID's own spread: each seed's motions apart
            seed_k = np.array([x["seed_k"] for x in r.scored])
            row["fid_by_seed"] = [
                round(M.frechet_distance(feats[seed_k == k], cap[seed_k == k]), 2)
                for k in range(seeds)
            ]
        base = aggregate(figures_of(new, r.episodes))
        row["ratios"] = {
            k: round(row[f"seconds_{k}"] / max(base[f"seconds_{k}"], 1e-9), 2) for k in STAGES
        }
        if r.episodes < len(eps):  # the defaults on the same (fewer) episodes
            row["new_default_on_these"] = {
                k: base[k] for k in ("success_pct", "goal_cm", "seconds_total")
            }
        if r is not new:
            row["paired"] = paired(new.scored, r.scored)
        table.append(row)
    return {"episodes": len(eps), "rows": table}


def figures_of(row: Row, episodes: int) -> list[dict]:
    return [
        {k: v for k, v in x.items() if k not in ("episode", "seed_k")}
        for x in row.scored
        if x["episode"] < episodes
    ]


def paired(base: list[dict], other: list[dict], resamples: int = BOOTSTRAP) -> dict:
    """`other`'s success minus `base`'s on the (episode, seed) pairs both ran, in points, with
    a 95 % percentile interval from resampling whole episodes (a seed's outcomes on one
    episode are not independent), and the pairs only one of them gets right."""
    b = {(x["episode"], x["seed_k"]): x["success"] for x in base}
    both = [x for x in other if (x["episode"], x["seed_k"]) in b]
    ep = np.array([x["episode"] for x in both])
    d = np.array([x["success"] - b[x["episode"], x["seed_k"]] for x in both], dtype=float)
    episodes = np.unique(ep)
    per = np.array([d[ep == e].sum() for e in episodes])
    counts = np.array([(ep == e).sum() for e in episodes])
    rng = np.random.default_rng(0)
    pick = rng.integers(0, len(episodes), size=(resamples, len(episodes)))
    boot = 100 * per[pick].sum(1) / counts[pick].sum(1)
    return {
        "pairs": len(both),
        "success_diff_pts": round(100 * float(d.mean()), 1),
        "ci95_pts": [
            round(float(np.percentile(boot, 2.5)), 1),
            round(float(np.percentile(boot, 97.5)), 1),
        ],
        "only_base": int((d < 0).sum()),
        "only_this": int((d > 0).sum()),
    }


def _brief(row: dict) -> dict:
    keys = ("episodes", "success_pct", "fid", "accel_mps2", "goal_cm", "seconds_total", "paired")
    return {k: row.get(k) for k in keys}


def _samples(pipe: Pipeline, eps: list, log) -> dict:
    """Seconds per request for 1 and for SAMPLES returned motions (the new default)."""
    out = {}
    for n in (1, SAMPLES):
        secs = [run_learned(pipe, ep, CONFIGS[NEW], ep.index, samples=n)[0].seconds for ep in eps]
        out[str(n)] = {k: round(float(np.mean([s[k] for s in secs])), 3) for k in STAGES}
    out["ratio"] = round(out[str(SAMPLES)]["total"] / out["1"]["total"], 2)
    log(f"samples: {out}")
    return out

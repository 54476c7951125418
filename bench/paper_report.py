"""docs/benchmark.md and its plots, from the result of `bench.paper.run_paper_bench`."""

from __future__ import annotations

import json
from pathlib import Path

from bench.paper import (
    BASELINE,
    CAPTURED,
    OURS,
    PAPER,
    PAPER_SECONDS,
    PAPER_TABLES,
    SINGLE,
)
from models.training import git_commit

PAPER_COLUMNS = (
    ("fid", "FID ↓", "{:.2f}"),
    ("success_pct", "Success (%)", "{:.1f}"),
    ("goal_cm", "Dist. to goal (cm)", "{:.2f}"),
    ("collision_pct", "Collision (%)", "{:.2f}"),
    ("hand_jpe_cm", "Hand JPE (cm)", "{:.2f}"),
    ("mjpe_cm", "MJPE (cm)", "{:.2f}"),
    ("root_err_cm", "Root trans. error (cm)", "{:.2f}"),
)
OUR_COLUMNS = (
    ("fid_train", "FID vs training", "{:.1f}"),
    ("grounded_pct", "Grounded (%)", "{:.1f}"),
    ("penetration_cm", "Max pen. (cm)", "{:.2f}"),
    ("skating_pct", "Foot skating (%)", "{:.2f}"),
    ("accel_mps2", "Accel. (m/s²)", "{:.2f}"),
    ("jerk_mps3", "Jerk (m/s³)", "{:.0f}"),
    ("path_ratio", "Wrist path ratio", "{:.2f}"),
    ("seconds_total", "s / sample", "{:.2f}"),
)
TITLES = {
    "reach-random": "Table 1 — reach, random split (held-out subjects and takes, training "
    "clutter types)",
    "reach-novel": "Table 4 — reach, novel scenes (held-out clutter types)",
    "reach-real": "Reach on the real meshes (no captured motion there: no FID floor, no "
    "JPE columns)",
}


def _cell(v, fmt: str) -> str:
    return "–" if v is None else fmt.format(v)


def _table(rows: list[dict], paper: dict[str, list[float]] | None) -> list[str]:
    cols = (*PAPER_COLUMNS, *OUR_COLUMNS)
    out = [
        "| Method | " + " | ".join(c[1] for c in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for r in rows:
        name = f"**{r['method']}**" if _is(r["method"], OURS) else r["method"]
        out.append(
            f"| {name} ({r['episodes']}) | "
            + " | ".join(_cell(r.get(k), f) for k, _, f in cols)
            + " |"
        )
    for name, vals in (paper or {}).items():
        cells = [f"{v:.3f}" if i == 0 else f"{v:.2f}" for i, v in enumerate(vals)]
        out.append(f"| *paper: {name}* | " + " | ".join(cells) + " |" + " |" * len(OUR_COLUMNS))
    return out


def _is(name: str, method: str) -> bool:
    """`name` (a result's row) is `method`; any "ours (...)" row is OURS (its label names the
    defaults of the run's commit)."""
    return name == method or (method == OURS and name.startswith("ours ("))


def _row(res: dict, method: str) -> dict | None:
    return next((r for r in res["rows"] if _is(r["method"], method)), None)


def _targets(result: dict) -> list[str]:
    lines = []
    for name in ("reach-random", "reach-novel", "reach-real"):
        res = result["sets"].get(name)
        if not res or not res["rows"]:
            continue
        ours, base = _row(res, OURS), _row(res, BASELINE)
        key = "fid" if ours and ours.get("fid") is not None else "fid_train"
        if ours and base and ours.get(key) is not None:
            ok = (
                ours[key] < base[key]
                and ours["collision_pct"] <= base["collision_pct"]
                and ours["success_pct"] >= base["success_pct"]
            )
            lines.append(
                f"- {name}: ours vs the non-learned baseline — {key} {ours[key]} vs "
                f"{base[key]}, collision {ours['collision_pct']} % vs "
                f"{base['collision_pct']} %, success {ours['success_pct']} % vs "
                f"{base['success_pct']} % (target: ahead on FID and collision at equal or "
                f"better success): {'met' if ok else 'NOT met'}."
            )
        cap = _row(res, CAPTURED)
        if ours and cap and cap.get("fid_train"):
            floor = cap["fid_train"]
            ratio = ours["fid_train"] / floor
            lines.append(
                f"- {name}: ours' FID vs training {ours['fid_train']} is {ratio:.2f}x the "
                f"held-out captured motion's {floor} (the floor; target <= 2x): "
                f"{'met' if ratio <= 2 else 'NOT met'}."
            )
        paper = _row(res, PAPER)
        if ours and paper and "on_paper_episodes" in ours:
            sub = ours["on_paper_episodes"]
            speed = paper["seconds_total"] / max(sub["seconds_total"], 1e-9)
            gap = sub["success_pct"] - paper["success_pct"]
            lines.append(
                f"- {name}: on the paper configuration's {paper['episodes']} episodes ours is "
                f"{speed:.1f}x faster ({sub['seconds_total']:.2f} s vs "
                f"{paper['seconds_total']:.2f} s) at {gap:+.1f} points of success "
                f"({sub['success_pct']} % vs {paper['success_pct']} %) (target >= 20x at "
                f"+-3 points): {'met' if speed >= 20 and abs(gap) <= 3 else 'NOT met'}."
            )
    return lines


def _time_table(result: dict) -> list[str]:
    res = result["sets"]["reach-random"]
    out = [
        "| Method | Stage 1 (s) | Stage 2 (s) | metrics (s) | total (s) |",
        "|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        if r["method"] == CAPTURED:
            continue
        cells = [r.get(f"seconds_{k}") for k in ("stage1", "stage2", "metrics", "total")]
        out.append(f"| {r['method']} | " + " | ".join(_cell(c, "{:.3f}") for c in cells) + " |")
    for name, sec in PAPER_SECONDS.items():
        out.append(f"| *paper: {name} (RTX 3090)* | | | | {sec:.2f} |")
    return out


def _task_tables(tasks: dict) -> list[str]:
    out = []
    climb = tasks.get("climb")
    if climb:
        out += [
            "### Table 2 — climb (held-out climbing takes; 4 limbs within 20 cm at both ends)",
            "",
            "| Method | Success (%) | Dist. to goal (cm) | MJPE (cm) | Root trans. error (cm) "
            "| frames held (%) | Accel. (m/s²) | s / sample |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in climb["rows"]:
            out.append(
                f"| {r['method']} ({r['episodes']}) | {100 * r['success']:.1f} | "
                f"{100 * r['goal_m']:.2f} | {100 * r['mjpe_m']:.2f} | "
                f"{100 * r['root_err_m']:.2f} | {100 * r.get('held_frames', float('nan')):.0f} | "
                f"{r['accel_mps2']:.1f} | {_cell(r.get('seconds'), '{:.2f}')} |"
            )
        out += [
            "| *paper: ours / single-stage / OmniControl* | 54.8 / 16.1 / 32.2 | "
            "21.21 / 47.31 / 30.05 | 23.89 / 29.27 / 25.54 | 27.18 / 24.88 / 26.41 | | | |",
            "",
        ]
    contact = tasks.get("contact")
    if contact:
        out += [
            "### Table 3 — contact (hands and feet at intermediate frames)",
            "",
            "| Method | Dist. to goals (cm) | all goals within 10 cm (%) | MJPE (cm) | "
            "Root trans. error (cm) | Max pen. (cm) | s / sample |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in contact["rows"]:
            out.append(
                f"| {r['method']} ({r['episodes']}) | {100 * r['goal_m']:.2f} | "
                f"{100 * r.get('goals_within_10cm', float('nan')):.0f} | "
                f"{100 * r['mjpe_m']:.2f} | {100 * r['root_err_m']:.2f} | "
                f"{100 * r.get('max_pen_m', float('nan')):.2f} | "
                f"{_cell(r.get('seconds'), '{:.2f}')} |"
            )
        out += [
            "| *paper: ours / single-stage / OmniControl* | 14.11 / 21.58 / 15.38 | | "
            "13.88 / 19.66 / 14.90 | 10.55 / 25.08 / 12.57 | | |",
            "",
        ]
    sit = tasks.get("sit")
    if sit:
        sm = sit["summary"]
        out += [
            "### Sit (the chair, stool and sofa meshes; not in the paper)",
            "",
            "| Seat | Meet targets | Pelvis (cm) | Hands (cm) | Max pen. (cm) |",
            "|---|---|---|---|---|",
        ]
        for name in ("chair", "stool", "sofa"):
            r = sm.get(name)
            if r:
                hands = "–" if r["hands_m"] is None else f"{100 * r['hands_m']:.1f}"
                out.append(
                    f"| {name} | {r['meets_targets']}/{r['episodes']} | "
                    f"{100 * r['pelvis_m']:.1f} | {hands} | {100 * r['max_penetration_m']:.1f} |"
                )
        out.append("")
    return out


def plots(result: dict, img: Path) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img.mkdir(parents=True, exist_ok=True)
    paths = {}
    sweep = result.get("sweep") or []
    if sweep:
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
        ddim = [r for r in sweep if "paper" not in r["config"]]
        ax.plot(
            [r["stage1_steps"] for r in ddim],
            [r["success_pct"] for r in ddim],
            "o-",
            label="ours: Stage 1 DDIM-k, Stage 2 DDIM-10",
        )
        for r in sweep:
            if "paper" in r["config"]:
                ax.plot(
                    [100],
                    [r["success_pct"]],
                    "s",
                    color="C3",
                    label="paper config: DDPM-100 both stages",
                )
        for r in sweep:
            ax.annotate(
                f"{r['seconds_total']:.1f} s",
                (r["stage1_steps"], r["success_pct"]),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=7,
            )
        ax.set_xscale("log")
        ax.set_xlabel("Stage 1 denoising steps")
        ax.set_ylabel("success (%)")
        ax.set_title(
            f"reach-random, first {sweep[0]['episodes']} episodes (s / sample noted)", fontsize=9
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths["steps"] = img / "bench_success_vs_steps.png"
        fig.savefig(paths["steps"])
        plt.close(fig)
    rows = [r for r in result["sets"]["reach-random"]["rows"] if r["method"] != CAPTURED]
    if rows:
        fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
        names = [r["method"] for r in rows]
        bottom = [0.0] * len(rows)
        for k, color in (("stage1", "C0"), ("stage2", "C1"), ("metrics", "C2")):
            vals = [r.get(f"seconds_{k}") or 0.0 for r in rows]
            ax.barh(names, vals, left=bottom, color=color, label=k)
            bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
        rest = [
            max(0.0, (r.get("seconds_total") or 0.0) - b) for r, b in zip(rows, bottom, strict=True)
        ]
        ax.barh(names, rest, left=bottom, color="C7", label="whole (no stages)")
        for k, r in enumerate(rows):
            total = r.get("seconds_total") or 0.0
            ax.text(total, k, f" {total:.2f} s", va="center", fontsize=7)
        ax.set_xlim(0, 1.2 * max((r.get("seconds_total") or 0.0) for r in rows))
        ax.set_xlabel(f"seconds per sample ({result['threads']} CPU threads)")
        ax.legend(fontsize=7, loc="lower right")
        ax.tick_params(axis="y", labelsize=7)
        fig.tight_layout()
        paths["time"] = img / "bench_time_per_sample.png"
        fig.savefig(paths["time"])
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    for k, (name, res) in enumerate(result["sets"].items()):
        for r in res["rows"]:
            if r["fid"] is None:
                continue
            ax.plot(r["fid"], r["success_pct"], "os^"[k % 3], color=f"C{k}")
            ax.annotate(
                r["method"].split(" (")[0],
                (r["fid"], r["success_pct"]),
                fontsize=6,
                textcoords="offset points",
                xytext=(3, 2),
            )
        ax.plot([], [], "os^"[k % 3], color=f"C{k}", label=name)
    ax.set_xscale("log")
    ax.set_xlabel("FID vs the set's captured motion (log; reach-real has none)")
    ax.set_ylabel("success (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths["fid"] = img / "bench_fid_vs_success.png"
    fig.savefig(paths["fid"])
    plt.close(fig)
    return paths


def write_report(result: dict, folder: Path) -> Path:
    """Write benchmark.md, benchmark.json and the plots (under img/) into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    pics = plots(result, folder / "img")
    (folder / "benchmark.json").write_text(json.dumps(result, indent=1) + "\n")
    commit = result.get("commit") or git_commit()
    lines = [
        "# Benchmark: the paper's tables on our data",
        "",
        f"Written by `{result['command']}` (commit `{commit[:10]}`) in "
        f"{result['seconds'] / 60:.1f} min on {result['machine']}. The raw figures: "
        "[benchmark.json](benchmark.json). Sets, methods and metrics: `bench/paper.py`, "
        "`bench/metrics.py`, `bench/baseline.py`.",
        "",
        "**Their data is CIRCLE, ours CMU.** The paper trains and tests on CIRCLE (VR reaching in "
        "furnished rooms: every take reaches, 2–3 s, many takes per subject); we have CMU "
        "motion capture (walks, jumps, dances, a little reaching, on an empty floor) with "
        "procedural clutter added, so the episodes are not the paper's: the goal is the "
        "captured right wrist at the last frame of a held-out 4-s window, and the clutter is "
        "ours. The numbers side by side say how the methods rank on each data set, not that "
        "one system beats the other on the same task. The paper's rows are in italics.",
        "",
        "Success: the right wrist within 10 cm of the goal at the last frame, no skinned vertex "
        "more than 4 cm inside the scene (the paper's definition) **and grounded** (at most "
        "5 % of frames without a foot on the floor, nothing > 2 cm below it). Collision: the "
        "share of frames with a vertex > 5 cm inside. Columns after the paper's are ours. "
        "Episode counts in brackets.",
        "",
    ]
    for name, res in result["sets"].items():
        if not res["rows"]:
            continue
        lines += [f"## {TITLES.get(name, name)}", ""]
        lines += _table(res["rows"], PAPER_TABLES.get(name))
        refs = res.get("fid_references") or {}
        if refs:
            lines += [
                "",
                "FID references — this set's captured motion with Gaussian noise (per axis, "
                "every joint and frame): "
                + ", ".join(
                    f"{k}: FID **{v['fid']}**, vs training {v['fid_train']}"
                    for k, v in refs.items()
                )
                + ".",
            ]
        lines.append("")
    lines += ["## Table 5 — seconds per sample (reach-random)", "", *_time_table(result), ""]
    div = result.get("diversity_cm") or {}
    if div:
        lines += [
            "## Diversity",
            "",
            "Mean pairwise joint distance (cm) of "
            f"{result['sizes'].get('diversity_samples', 4)} motions sampled for one request "
            f"(first {result['sizes']['diversity']} reach-random episodes); the paper's "
            "configuration was not sampled 4 times (it costs 4 x its time).",
            "",
            "| Method | diversity (cm) |",
            "|---|---|",
            *[f"| {m} | {v:.2f} |" for m, v in div.items()],
            "",
        ]
    if result.get("sweep"):
        lines += [
            "## Success against denoising steps",
            "",
            "| Config (Stage 1 / Stage 2) | Success (%) | Dist. to goal (cm) | s / sample |",
            "|---|---|---|---|",
            *[
                f"| {r['config']} ({r['episodes']}) | {r['success_pct']} | {r['goal_cm']} | "
                f"{r['seconds_total']} |"
                for r in result["sweep"]
            ],
            "",
        ]
    if result.get("tasks"):
        lines += ["## The other tasks", "", *_task_tables(result["tasks"])]
    lines += ["## Targets (issue: the benchmark)", "", *_targets(result), ""]
    lines += [
        "## Reading the numbers",
        "",
        "- The captured motion fails our success test often: the held-out subject 14 jumps to "
        "grab and tiptoes, so its windows leave the floor (not grounded), and their last-frame "
        "goals lie above a standing reach; every method is scored on those goals.",
        "- MJPE, hand JPE and root error are large for every method: only the start pose and "
        "the last wrist position are given, and the captured actors walk, jump and turn on "
        "their own way there (the paper's CIRCLE takes are all reaches).",
        "- FID vs training: the held-out subjects are far from the training distribution, so "
        "generated motion (which looks like the training data) lands below the captured floor; "
        "the paper's FID column (against the set's captured motion) is the one to compare, "
        "with the noise references beside it.",
        "- The non-learned baseline grounds its lowest foot joint, not the skinned sole: at "
        "toe-off its mesh dips ~4 cm below the floor, which fails the grounded test on the "
        "real scenes' flat floors (the start pose there stands exactly on the floor).",
        "",
    ]
    lines += ["## Plots", ""]
    for key, path in pics.items():
        lines += [f"![{key}](img/{path.name})", ""]
    gallery = folder / "img" / "gallery"
    if gallery.exists():
        lines += ["## Gallery", ""]
        for p in sorted(gallery.glob("*")):
            lines += [f"![{p.stem}](img/gallery/{p.name})", ""]
    lines += [
        "## How the numbers are made",
        "",
        f"- Methods: **{OURS}** = the service's defaults; **{PAPER}** = `sampler=ddpm, "
        "stage1_steps=100, stage2_steps=100, best_of=1` on the first "
        f"{result['sizes']['paper']} episodes of each reach set; **{SINGLE}** = the Stage 2 "
        "base model alone guided through FK by the Stage 1 objective (DDIM-20); **w/o "
        "collision guidance** / **w/o path feature** = the defaults with that part off; "
        f"**{BASELINE}** = A* root path on the walkable map + a walk cycle from the data "
        f"({result['walk_cycle']}) time-warped along it + analytic two-bone IK of the arm "
        "(`bench/baseline.py`).",
        "- FID (the paper's column): the Frechet distance between a method's motions and the "
        "set's captured (held-out) motions, in the latent space of a small 1D-conv autoencoder "
        "trained on the training split only (`models/fid/encoder.py`, card "
        "`models/checkpoints/motion_encoder.json`). **FID vs training**: the same against the "
        "training split's grounded windows; the captured row's value there is the floor (the "
        "held-out subjects — a walker, a jumper-reacher — are far from the training "
        "distribution, so that floor is high). The noise references say what a number means; "
        "every FID of a set uses the same number of motions.",
        "- Penetration, collision and grounding: every vertex of the skinned body, every frame, "
        "against the scene's exact geometry and the floor (`models/skinned_metrics.py`).",
        "",
    ]
    path = folder / "benchmark.md"
    path.write_text("\n".join(lines) + "\n")
    return path

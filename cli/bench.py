"""`goalmotion bench stage1 | stage2 | pipeline | contact | real | speed | ...`: figures."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from models.settings import PROJECT_ROOT, get_settings

app = typer.Typer(no_args_is_help=True, add_completion=False)


def _log(msg) -> None:
    print(msg, file=sys.stderr, flush=True)


def _save(result: dict, name: str, as_json: bool) -> bool:
    """`result` written to `artifacts/<name>.json`, and printed as JSON with `--json` (then
    True: the caller prints nothing else)."""
    out = get_settings().artifacts_dir / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result))
    if as_json:
        print(json.dumps(result))
    return as_json


def _print(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
        return
    for row in result.get("rows", []):
        print("  ".join(f"{k}={v}" for k, v in row.items()))


@app.command("stage1")
def stage1(
    episodes: Annotated[int, typer.Option(help="Episodes per clutter set.")] = 100,
    threads: int = 2,
    figure: Annotated[bool, typer.Option(help="Also draw artifacts/stage1_episodes.png.")] = False,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Key-joint evaluation on held-out takes with procedural clutter."""
    from bench.stage1 import run_bench
    from models.body import load_body
    from models.data.build import build

    s = get_settings()
    data, body = build(s.mocap_dir, s.cache_dir), load_body(s.body_dir)
    if figure:
        from bench.stage1 import episode_figure

        png = s.artifacts_dir / "stage1_episodes.png"
        _log(f"figure: {episode_figure(data, body, s.cache_dir, png)}")
    res = run_bench(data, body, s.cache_dir, episodes=episodes, threads=threads, log=_log)
    _print(res, as_json)


@app.command("stage2")
def stage2(
    windows: Annotated[int, typer.Option(help="Test windows.")] = 50,
    threads: int = 2,
    ablation: Annotated[
        Path | None,
        typer.Option(
            help="Contact-channel ablation: a checkpoint trained without contacts (`train stage2 "
            "--no-contacts --lambda-key 0 --steps 5894`), compared with the run-1 model "
            "(`--baseline`); draws docs/img/stage2_contact_ablation.png."
        ),
    ] = None,
    baseline: Annotated[
        Path | None,
        typer.Option(
            help="The with-contacts checkpoint of the same recipe and steps (run 1: "
            "`git show eac80a3:models/checkpoints/stage2.pt`)."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Stage 2 alone on captured key joints: tracking, MJPE, foot skating, with/without the
    key-joint projection."""
    from bench.stage2 import ablation_figure, run_bench
    from models.data.build import build
    from models.stage2.checkpoint import stage2_path

    s = get_settings()
    if ablation is not None:
        if baseline is None:
            raise typer.BadParameter("--ablation needs --baseline (the with-contacts model)")
        ckpts = {"with contacts (run 1)": baseline, "without contacts": ablation}
    else:
        ckpts = {"stage2.pt": stage2_path()}
    res = run_bench(build(s.mocap_dir, s.cache_dir), ckpts, windows, threads=threads, log=_log)
    if ablation is not None:
        png = ablation_figure(res, PROJECT_ROOT / "docs" / "img" / "stage2_contact_ablation.png")
        _log(f"figure: {png}")
    _print(res, as_json)


@app.command("pipeline")
def pipeline(
    episodes: Annotated[int, typer.Option(help="Episodes (seen clutter).")] = 50,
    threads: int = 2,
    only: Annotated[list[str] | None, typer.Option(help="Run only this row (repeatable).")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Two-stage pipeline vs the captured motion and the single-stage baseline."""
    from bench.pipeline import run_bench
    from models.body import load_body
    from models.data.build import build

    s = get_settings()
    res = run_bench(
        build(s.mocap_dir, s.cache_dir),
        load_body(s.body_dir),
        s.cache_dir,
        episodes=episodes,
        threads=threads,
        only=only,
        log=_log,
    )
    _print(res, as_json)


@app.command("contact")
def contact(
    episodes: Annotated[int, typer.Option(help="Episodes (seen clutter).")] = 50,
    threads: int = 2,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """The contact task (goals on hands and feet at intermediate frames) vs captured motion."""
    from bench.contact import run_contact_bench
    from models.body import load_body
    from models.data.build import build

    s = get_settings()
    res = run_contact_bench(
        build(s.mocap_dir, s.cache_dir),
        load_body(s.body_dir),
        s.cache_dir,
        episodes=episodes,
        threads=threads,
        log=_log,
    )
    _print(res, as_json)


@app.command("climb")
def climb(
    episodes: Annotated[int, typer.Option(help="Episodes (held-out climbing takes).")] = 200,
    threads: int = 2,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """The climb task (both hands and feet on holds at the first and last frame), Table 2."""
    from bench.climb import run_climb_bench
    from models.body import load_body
    from models.data.build import build

    s = get_settings()
    res = run_climb_bench(
        build(s.mocap_dir, s.cache_dir),
        load_body(s.body_dir),
        episodes=episodes,
        threads=threads,
        log=_log,
    )
    _print(res, as_json)


@app.command("sit")
def sit(
    threads: int = 2,
    figures: Annotated[
        Path | None, typer.Option(help="Write one picture per episode here.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Sitting on the chair, stool and sofa meshes (pelvis and hand goals), measured."""
    from bench.sit import run_sit_bench

    _print(run_sit_bench(threads=threads, figures=figures, log=_log), as_json)


@app.command("speed")
def speed(
    clutter: Annotated[int, typer.Option(help="reach-random episodes (the first N).")] = 40,
    real: Annotated[int, typer.Option(help="reach-real episodes (the first N).")] = 20,
    paper: Annotated[int, typer.Option(help="Episodes per set for the paper config.")] = 10,
    samples_episodes: Annotated[int, typer.Option(help="Episodes for samples 1 vs 4.")] = 10,
    seeds: Annotated[int, typer.Option(min=1, help="Sampling seeds per episode.")] = 1,
    configs: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated configuration keys (bench/speed.py CONFIGS; `new` required)."
        ),
    ] = None,
    stage1: Annotated[
        list[Path] | None, typer.Option(help="A reach Stage 1 checkpoint to run as a row.")
    ] = None,
    stage2: Annotated[
        list[Path] | None, typer.Option(help="A Stage 2 checkpoint to run as a row.")
    ] = None,
    threads: int = 2,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """The defaults vs the previous defaults (DDIM-8) vs the distilled Stage 1 vs Stage 2 at
    DDIM-4 vs the guidance through the base U-Net only vs the paper's configuration (and any
    other checkpoints), in one run, on the same episodes and seeds."""
    from bench.speed import CONFIGS, Candidate, run_speed_bench
    from models.body import load_body
    from models.data.build import build

    keys = None if configs is None else tuple(k.strip() for k in configs.split(",") if k.strip())
    if keys is not None and ("new" not in keys or set(keys) - set(CONFIGS)):
        raise typer.BadParameter(
            f"keys from {', '.join(CONFIGS)}, `new` among them", param_hint="--configs"
        )
    cands = tuple(Candidate(1, p) for p in stage1 or []) + tuple(
        Candidate(2, p) for p in stage2 or []
    )
    for c in cands:
        if not c.path.is_file():
            raise typer.BadParameter(f"no checkpoint at {c.path}", param_hint=f"--stage{c.stage}")
    s = get_settings()
    res = run_speed_bench(
        build(s.mocap_dir, s.cache_dir),
        load_body(s.body_dir),
        s.cache_dir,
        clutter=clutter,
        real=real,
        paper=paper,
        samples_episodes=samples_episodes,
        threads=threads,
        configs=keys,
        candidates=cands,
        seeds=seeds,
        log=_log,
    )
    res["command"] = " ".join(
        [
            f"goalmotion bench speed --clutter {clutter} --real {real} --paper {paper}",
            f"--samples-episodes {samples_episodes} --seeds {seeds} --threads {threads}",
            *([f"--configs {','.join(keys)}"] if keys else []),
            *[f"--stage{c.stage} {c.path}" for c in cands],
        ]
    )
    if _save(res, "bench-speed", as_json):
        return
    for name, st in res["sets"].items():
        for row in st["rows"]:
            keys_ = ("success_pct", "fid", "accel_mps2", "goal_cm", "seconds_total", "paired")
            print(name, row["config"], {k: row.get(k) for k in keys_})


@app.command("profile")
def profile(
    rounds: Annotated[int, typer.Option(min=1, help="Timed warm reaches.")] = 6,
    sampled: Annotated[int, typer.Option(min=1, help="Reaches under the stack sampler.")] = 20,
    top: Annotated[int, typer.Option(min=1, help="Functions listed per table.")] = 25,
    interval: Annotated[float, typer.Option(min=0.001, help="Seconds between samples.")] = 0.005,
    threads: int = 2,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Where a warm reach's time goes: the README's living-room reach, each stage's seconds
    and the functions that take them (an in-process stack sampler)."""
    from bench.profile import living_room_reach, run_profile

    s = get_settings()
    generate = living_room_reach(s.scenes_dir, s.cache_dir, threads)
    res = run_profile(generate, rounds=rounds, sampled=sampled, interval=interval, top=top)
    res["command"] = (
        f"goalmotion bench profile --rounds {rounds} --sampled {sampled} --top {top} "
        f"--interval {interval} --threads {threads}"
    )
    if _save(res, "bench-profile", as_json):
        return
    print("seconds a reach (mean / min of", rounds, "warm reaches):", res["seconds"])
    print(f"{res['samples']} samples over {sampled} reaches")
    for which in ("inclusive", "self"):
        print(f"-- {which} share")
        for name, share in res[which]:
            print(f"{100 * share:5.1f} %  {name}")


@app.command("process")
def process(
    runs: Annotated[int, typer.Option(help="Fresh processes per timing (median).")] = 3,
    jobs: Annotated[int, typer.Option(help="Jobs for the worker-memory figure.")] = 100,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """`goalmotion generate` wall clock, worker cold start, worker memory over many jobs."""
    from bench.process import run_process_bench

    s = get_settings()
    res = run_process_bench(
        s.scenes_dir, s.artifacts_dir / "bench-process", runs=runs, jobs=jobs, log=_log
    )
    res["command"] = f"goalmotion bench process --runs {runs} --jobs {jobs}"
    (s.artifacts_dir / "bench-process.json").write_text(json.dumps(res))
    if as_json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(k, v)


@app.command("service")
def service(
    jobs: Annotated[int, typer.Option(help="Jobs for the 1-worker run (2x for 2 workers).")] = 6,
    pollers: Annotated[int, typer.Option(help="Concurrent status pollers.")] = 100,
    poll_seconds: Annotated[float, typer.Option(help="Seconds of polling.")] = 15.0,
    torch_threads: Annotated[int, typer.Option(help="torch threads per worker.")] = 1,
    pipeline_loader: Annotated[str | None, typer.Option(help="Pipeline import path.")] = None,
    redis_url: Annotated[str | None, typer.Option(help="Use this Redis (default: own).")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Service: submit-to-start latency, status polls under load, jobs/min with 1 and 2 workers."""
    from bench.service import run_service_bench

    res = run_service_bench(
        jobs=jobs,
        pollers=pollers,
        poll_seconds=poll_seconds,
        torch_threads=torch_threads,
        pipeline_loader=pipeline_loader,
        redis_url=redis_url,
        log=_log,
    )
    _print(res, as_json)


@app.command("load")
def load(
    clients: Annotated[int, typer.Option(help="Concurrent clients (one SSE per job).")] = 200,
    jobs: Annotated[int, typer.Option(help="Jobs submitted at once.")] = 50,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 2,
    poll_interval_s: Annotated[float, typer.Option(help="Seconds between a poller's GETs.")] = 0.5,
    pipeline_loader: Annotated[str | None, typer.Option(help="Pipeline import path.")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Load: many clients polling and streaming SSE while jobs run on 2 workers (loopback)."""
    from bench.load import run_load_bench

    res = run_load_bench(
        clients=clients,
        jobs=jobs,
        workers=workers,
        poll_interval_s=poll_interval_s,
        pipeline_loader=pipeline_loader,
        log=_log,
    )
    _print(res, as_json)


@app.command("real")
def real(
    only: Annotated[
        list[str] | None,
        typer.Option(help="Only these meshes (bench/real_episodes.py MESHES names); repeatable."),
    ] = None,
    seed: int = 0,
    threads: Annotated[int, typer.Option(help="torch threads of the service's worker.")] = 2,
    figures: Annotated[
        Path | None,
        typer.Option(help="Folder for pictures of every failure and each mesh's first success."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Reach on the real meshes of shared/data/scenes through the service (upload -> job ->
    glb), measured on the skinned glb against the exact scene; prints the README table."""
    from bench.real import MESHES, run_real_bench, table

    names = {m.name for m in MESHES}
    for name in only or []:
        if name not in names:
            raise typer.BadParameter(
                f"{name!r}: one of {', '.join(sorted(names))}", param_hint="--only"
            )
    res = run_real_bench(
        seed=seed, only=tuple(only or ()), threads=threads, figures=figures, log=_log
    )
    if as_json:
        print(json.dumps(res))
    else:
        print(table(res))


@app.command("paper")
def paper(
    quick: Annotated[bool, typer.Option(help="A few episodes per set: a smoke test.")] = False,
    threads: int = 2,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Where docs/benchmark.md and its plots go (default: docs/, or "
            "artifacts/bench-paper-quick with --quick)."
        ),
    ] = None,
    tasks: Annotated[bool, typer.Option(help="Also the climb, contact and sit sets.")] = True,
    gallery: Annotated[
        bool, typer.Option(help="Render the gallery (headless Chromium) into <out>/img/gallery.")
    ] = True,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """The paper's Tables 1, 4 and 5 (and the other tasks) on our data: docs/benchmark.md."""
    from bench.paper import Sizes, run_paper_bench
    from bench.paper_report import write_report
    from models.body import load_body
    from models.data.build import build

    s = get_settings()
    sizes = Sizes.quick() if quick else Sizes()
    picks = s.artifacts_dir / ("bench-paper-quick" if quick else "bench-paper") / "gallery.pkl"
    folder = out or (s.artifacts_dir / "bench-paper-quick" if quick else PROJECT_ROOT / "docs")
    res = run_paper_bench(
        build(s.mocap_dir, s.cache_dir),
        load_body(s.body_dir),
        s.cache_dir,
        sizes,
        threads=threads,
        tasks=tasks,
        gallery_out=s.artifacts_dir
        / ("bench-paper-quick" if quick else "bench-paper")
        / "gallery.pkl",
        log=_log,
    )
    res["command"] = "goalmotion bench paper" + (" --quick" if quick else "")
    if gallery:
        from bench.gallery import render_gallery

        render_gallery(picks, folder / "img" / "gallery", log=_log, frames=sizes.gallery_frames)
    raw = s.artifacts_dir / ("bench-paper-quick" if quick else "bench-paper") / "result.json"
    raw.write_text(json.dumps(res))  # first: a report that fails can be rewritten from it
    _log(f"report: {write_report(res, folder)}")
    if as_json:
        print(json.dumps(res))


@app.command("paper-report")
def paper_report(
    result: Annotated[Path, typer.Option(help="The run's result.json.")] = Path(
        "artifacts/bench-paper/result.json"
    ),
    gallery: Annotated[bool, typer.Option(help="Render the gallery from its picks first.")] = False,
    out: Annotated[Path, typer.Option(help="Where benchmark.md goes.")] = PROJECT_ROOT / "docs",
) -> None:
    """Rewrite docs/benchmark.md (and the gallery) from a finished `bench paper` run."""
    from bench.paper_report import write_report

    res = json.loads(result.read_text())
    if gallery:
        from bench.gallery import render_gallery

        render_gallery(result.with_name("gallery.pkl"), out / "img" / "gallery", log=_log)
    _log(f"report: {write_report(res, out)}")

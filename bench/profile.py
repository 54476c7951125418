"""`goalmotion bench profile`: where a warm reach's time goes.

The README's living-room reach (the one `goalmotion bench process` times) in one warm process:
`warmup` reaches, then `rounds` timed ones (each stage's seconds, mean and min), then `sampled`
reaches under an in-process stack sampler (`StackSampler`): a thread that reads the main
thread's Python stack every `interval` s and counts, per function, the samples in which it is
on the stack (inclusive share) and on top (self share: its own Python and the torch / NumPy
calls it makes; those release the GIL, so the sampler sees them as their caller's time). A
stretch of pure Python holds the GIL and the sampler gets its turn only at the interpreter's
switch interval (5 ms), so each sample weighs the time since the one before. Only samples
inside `Pipeline.generate` count.
"""

from __future__ import annotations

import statistics
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from bench.process import REACH, SCENES

ROOT = "Pipeline.generate"  # samples whose stack holds this function count
_REPO = str(Path(__file__).resolve().parents[1]) + "/"


def frame_name(frame: FrameType) -> str:
    """`path:qualname` of a frame's function, the path from the repository root (or from
    site-packages for a library)."""
    code = frame.f_code
    path = code.co_filename
    if "site-packages/" in path:
        path = path.split("site-packages/", 1)[1]
    elif path.startswith(_REPO):
        path = path[len(_REPO) :]
    return f"{path}:{code.co_qualname}"


class StackSampler:
    """Samples one thread's Python stack every `interval` s while in a `with` block; a sample
    counts only when a function named `root` (a qualname) is on the stack, and only the root
    and the frames it called count in it. Each sample weighs the time since the one before:
    while the sampled thread runs Python it holds the GIL, and the sampler waits up to the
    switch interval for its turn, so such stretches are sampled less often and weigh more."""

    def __init__(
        self, root: str = ROOT, interval: float = 0.005, thread_id: int | None = None
    ) -> None:
        self.root = root
        self.interval = interval
        self.thread_id = threading.get_ident() if thread_id is None else thread_id
        self.inclusive: Counter[str] = Counter()  # seconds by function
        self.own: Counter[str] = Counter()
        self.samples = 0
        self.seconds = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stack-sampler", daemon=True)

    def __enter__(self) -> StackSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._stop.wait(self.interval):
            now = time.perf_counter()
            weight, last = now - last, now
            frame = sys._current_frames().get(self.thread_id)
            names = []
            while frame is not None:
                names.append(frame_name(frame))
                frame = frame.f_back
            at = next((i for i, n in enumerate(names) if n.endswith(":" + self.root)), None)
            if at is None:
                continue
            self.samples += 1
            self.seconds += weight
            self.own[names[0]] += weight
            for name in set(names[: at + 1]):  # the root and what it called
                self.inclusive[name] += weight

    def shares(self, which: str = "inclusive", top: int = 25) -> list[tuple[str, float]]:
        """The `top` functions by share of the counted samples (0..1), largest first."""
        counts = self.inclusive if which == "inclusive" else self.own
        total = self.seconds or 1.0
        return [(k, v / total) for k, v in counts.most_common(top)]


def run_profile(
    generate: Callable[[], dict],
    warmup: int = 2,
    rounds: int = 6,
    sampled: int = 20,
    interval: float = 0.005,
    top: int = 25,
) -> dict:
    """`generate()` runs one reach and returns its per-stage seconds."""
    for _ in range(warmup):
        generate()
    timed = [generate() for _ in range(rounds)]
    seconds = (
        {
            k: {
                "mean": round(statistics.fmean(t[k] for t in timed), 4),
                "min": round(min(t[k] for t in timed), 4),
            }
            for k in timed[0]
        }
        if timed
        else {}
    )
    t0 = time.perf_counter()
    with StackSampler(interval=interval) as sampler:
        for _ in range(sampled):
            generate()
    wall = time.perf_counter() - t0
    return {
        "rounds": rounds,
        "seconds": seconds,
        "sampled_reaches": sampled,
        "sampled_seconds_per_reach": round(wall / max(sampled, 1), 4),
        "samples": sampler.samples,
        "interval_s": interval,
        "inclusive": [[k, round(v, 4)] for k, v in sampler.shares("inclusive", top)],
        "self": [[k, round(v, 4)] for k, v in sampler.shares("self", top)],
    }


def living_room_reach(scenes_dir: Path, cache_dir: Path, threads: int) -> Callable[[], dict]:
    """The README's living-room reach as a `generate()` for `run_profile` (the scene from the
    scene cache, built on first use; the pipeline loaded once)."""
    from models.pipeline import Pipeline
    from models.request import JobRequest
    from models.scene.cache import SceneCache
    from models.scene.config import SceneConfig

    mesh, up = SCENES[1]
    cache = SceneCache.local(cache_dir / "scenes", SceneConfig())
    scene, _ = cache.get_or_build(scenes_dir / mesh, up_axis=up)
    pipe = Pipeline.load(threads=threads)
    req = JobRequest(**REACH)
    return lambda: pipe.generate(scene, req).seconds

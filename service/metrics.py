"""Prometheus metrics, aggregated in Redis so that every API replica reports the whole
service, whichever machine ran the jobs:

- `goalmotion_jobs{state}`: jobs queued / running now (RQ queue and started registry) and
  finished since the Redis data began, by final state (succeeded / failed / canceled);
- `goalmotion_queue_depth{queue}`: jobs waiting on each RQ queue;
- `goalmotion_job_seconds`: histogram of whole-job sampler time;
- `goalmotion_sampler_seconds{stage}`: histogram per stage (stage1, stage2, metrics);
- `goalmotion_queue_wait_seconds`: histogram of submit-to-start time;
- `goalmotion_workers`: workers with a recent heartbeat.

Workers write the histograms' buckets with HINCRBY when a job ends (`jobs.state.observe`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import anyio
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import GaugeMetricFamily, HistogramMetricFamily, Metric
from prometheus_client.exposition import CONTENT_TYPE_LATEST

from jobs.state import HISTOGRAMS, read_histogram

if TYPE_CHECKING:
    from service.context import ServiceContext


class _Snapshot:
    def __init__(self, families) -> None:
        self.families = families

    def collect(self):
        return self.families


async def render_metrics(ctx: ServiceContext) -> tuple[bytes, str]:
    r = ctx.aredis
    jobs_q, scenes_q = ctx.jobs_queue, ctx.scenes_queue
    async with r.pipeline(transaction=False) as p:
        p.llen(jobs_q.key)
        p.llen(scenes_q.key)
        p.zcard(jobs_q.started_job_registry.key)
        p.hgetall(ctx.keys.stats())
        for name in HISTOGRAMS:
            p.hgetall(ctx.keys.hist(name))
        res = await p.execute()
    depth_jobs, depth_scenes, running, stats = res[:4]
    hists = dict(zip(HISTOGRAMS, res[4:], strict=True))
    stats = {k.decode(): int(v) for k, v in stats.items()}

    jobs = GaugeMetricFamily(
        "goalmotion_jobs",
        "Jobs by state (queued / running now; final states counted since the data began).",
        labels=["state"],
    )
    jobs.add_metric(["queued"], depth_jobs)
    jobs.add_metric(["running"], running)
    for state in ("succeeded", "failed", "canceled"):
        jobs.add_metric([state], stats.get(state, 0))
    depth = GaugeMetricFamily("goalmotion_queue_depth", "Jobs waiting per queue.", labels=["queue"])
    depth.add_metric([jobs_q.name], depth_jobs)
    depth.add_metric([scenes_q.name], depth_scenes)
    workers = GaugeMetricFamily("goalmotion_workers", "Workers with a recent heartbeat.")
    workers.add_metric([], await anyio.to_thread.run_sync(ctx.live_workers))

    families: list[Metric] = [jobs, depth, workers]
    for metric, help_text in (
        ("job_seconds", "Sampler time of whole jobs (s)."),
        ("queue_wait_seconds", "Submit-to-start time (s)."),
    ):
        buckets, total, _ = read_histogram(hists[metric], metric)
        h = HistogramMetricFamily(f"goalmotion_{metric}", help_text)
        h.add_metric([], buckets, total)
        families.append(h)
    stage = HistogramMetricFamily(
        "goalmotion_sampler_seconds", "Sampler time by stage (s).", labels=["stage"]
    )
    for name in HISTOGRAMS:
        if name.startswith("sampler_seconds:"):
            buckets, total, _ = read_histogram(hists[name], name)
            stage.add_metric([name.split(":", 1)[1]], buckets, total)
    families.append(stage)

    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Snapshot(families))
    return generate_latest(registry), CONTENT_TYPE_LATEST

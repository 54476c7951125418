"""Settings the API and the workers share, from environment variables (prefix `GOALMOTION_`,
except `REDIS_URL`): where Redis is, the key prefix and queues, a job's limits and lifetimes,
how the pipeline is loaded, the worker lease and the scene cache.

`goalmotion worker` reads `JobSettings`; the API reads `service.settings.ServiceSettings`, which
is these plus the HTTP-only settings. In the embedded mode the API process also runs worker
threads, which get the API's own settings object (a `JobSettings` too). Nothing else in
`jobs/`, `service/` or `worker/` reads the environment.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from models.scene.config import SceneConfig

DEFAULT_PIPELINE = "models.pipeline:Pipeline.load"
DEFAULT_VALIDATOR = "models.validation:Validator.load"  # no torch: what the API process loads


class JobSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="GOALMOTION_", extra="ignore")

    # ---- Redis and the queue ----
    redis_url: str | None = Field(
        None,
        validation_alias=AliasChoices("REDIS_URL", "GOALMOTION_REDIS_URL"),
        description="Redis URL (e.g. redis://127.0.0.1:6379/0). Unset: `goalmotion serve` runs "
        "the embedded mode (in-process fakeredis server and a worker thread, no Redis needed).",
    )
    key_prefix: str = Field(
        "goalmotion",
        description="Prefix of the service's own Redis keys (job records, "
        "results, event streams, scenes, idempotency keys, metrics).",
    )
    queue_name: str = Field(
        "goalmotion",
        description="RQ queue of motion jobs; scene builds use `<name>-scenes`, "
        "which workers serve first.",
    )

    # ---- jobs ----
    job_timeout_s: int = Field(600, description="A job running longer than this is failed.")
    job_retries: int = Field(
        2, description="Times a job whose worker died (no heartbeat) is put back on the queue."
    )
    result_ttl_s: int = Field(
        24 * 3600,
        description="Finished jobs, their results and event streams are kept this "
        "long; afterwards the job's routes answer 410 Gone.",
    )
    tombstone_ttl_s: int = Field(
        7 * 24 * 3600, description="How long an expired job id keeps answering 410 (not 404)."
    )
    events_maxlen: int = Field(
        2000,
        description="Events kept per job stream (approximate MAXLEN; progress events are "
        "one per sampler step).",
    )

    # ---- workers ----
    torch_threads: int = Field(1, description="torch.set_num_threads in each worker.")
    worker_nice: int = Field(
        10,
        ge=0,
        le=19,
        description="Niceness a `goalmotion worker` process adds to itself, so that an API on "
        "the same host keeps answering status polls and streams while the workers use every "
        "core (0: none).",
    )
    pipeline_loader: str = Field(
        DEFAULT_PIPELINE,
        description="Import path of the function that loads "
        "the pipeline (called once per process with `threads=`); tests point it at a stub.",
    )
    validator_loader: str | None = Field(
        None,
        description="Import path of the function that loads what the API validates jobs "
        "with before queueing them (called once per process with `threads=`). None: the "
        "torch-free `models.validation:Validator.load` for the default pipeline, the "
        "pipeline itself for any other loader (a stub validates as it generates).",
    )
    preload_pipeline: bool = Field(
        True,
        description="Load the models when a process starts rather than on first use: a "
        "worker's pipeline, the API's validator.",
    )
    heartbeat_s: int = Field(
        5, description="A busy worker renews its job's lease this often (seconds)."
    )
    heartbeat_grace_s: int = Field(
        10,
        description="A job's lease lasts heartbeat_s + this; a job whose lease ran out "
        "(worker killed) is retried by another worker's maintenance pass.",
    )
    maintenance_interval_s: int = Field(
        10,
        description="How often an idle worker runs RQ's registry maintenance (abandoned-job "
        "detection and retry).",
    )
    worker_ttl_s: int = Field(
        30,
        description="RQ worker TTL; an idle worker wakes every worker_ttl_s - 15 s (at "
        "least 1), so this also bounds how late maintenance runs on an idle worker.",
    )

    # ---- scenes ----
    scene_cache_dir: Path | None = Field(
        None,
        description="Scene cache (blob store) directory, shared by the API and every "
        "worker. Default: `GOALMOTION_CACHE_DIR`/scenes.",
    )
    scene_lru: int = Field(8, description="Loaded scenes the API keeps for job validation.")

    def scene_config(self) -> SceneConfig:
        return SceneConfig()

    def validator_path(self) -> str:
        """`validator_loader`, or its default (see its description)."""
        if self.validator_loader:
            return self.validator_loader
        return (
            DEFAULT_VALIDATOR if self.pipeline_loader == DEFAULT_PIPELINE else self.pipeline_loader
        )

    def scene_root(self) -> Path:
        if self.scene_cache_dir is not None:
            return self.scene_cache_dir
        from models.settings import get_settings

        return get_settings().cache_dir / "scenes"


def queue_names(settings: JobSettings) -> tuple[str, str]:
    """(scene-build queue, job queue); workers serve them in this order."""
    return f"{settings.queue_name}-scenes", settings.queue_name


@lru_cache
def get_job_settings() -> JobSettings:
    return JobSettings()

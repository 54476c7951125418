"""Service settings, from environment variables (prefix `GOALMOTION_`, except `REDIS_URL`).

Read once by the CLI (`goalmotion serve` / `goalmotion worker`) and passed into `create_app`
and the workers; nothing else in `service/` or `worker/` reads the environment. Every field is
documented here and in the README; `goalmotion serve --help` names the command-line options.
"""

from functools import lru_cache
from pathlib import Path

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from models.scene.config import SceneConfig
from models.settings import PROJECT_ROOT

_SCENE_DEFAULTS = SceneConfig()


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="GOALMOTION_", extra="ignore")

    # ---- Redis and the queue ----
    redis_url: str | None = Field(
        None, validation_alias=AliasChoices("REDIS_URL", "GOALMOTION_REDIS_URL"),
        description="Redis URL (e.g. redis://127.0.0.1:6379/0). Unset: `goalmotion serve` runs "
        "the embedded mode (in-process fakeredis server and a worker thread, no Redis needed).",
    )
    key_prefix: str = Field(
        "goalmotion", description="Prefix of the service's own Redis keys (job records, "
        "results, event streams, scenes, idempotency keys, metrics)."
    )
    queue_name: str = Field(
        "goalmotion", description="RQ queue of motion jobs; scene builds use `<name>-scenes`, "
        "which workers serve first."
    )

    # ---- jobs ----
    job_timeout_s: int = Field(600, description="A job running longer than this is failed.")
    job_retries: int = Field(
        2, description="Times a job whose worker died (no heartbeat) is put back on the queue."
    )
    result_ttl_s: int = Field(
        24 * 3600, description="Finished jobs, their results and event streams are kept this "
        "long; afterwards the job's routes answer 410 Gone."
    )
    tombstone_ttl_s: int = Field(
        7 * 24 * 3600, description="How long an expired job id keeps answering 410 (not 404)."
    )
    idempotency_ttl_s: int = Field(
        24 * 3600, description="How long an `Idempotency-Key` maps to the job it created."
    )
    max_queued_jobs: int = Field(
        1000, description="POST /v1/jobs answers 503 while this many jobs wait in the queue."
    )
    events_maxlen: int = Field(
        2000, description="Events kept per job stream (approximate MAXLEN; progress events are "
        "one per sampler step)."
    )

    # ---- workers ----
    torch_threads: int = Field(1, description="torch.set_num_threads in each worker.")
    pipeline_loader: str = Field(
        "models.pipeline:Pipeline.load", description="Import path of the function that loads "
        "the pipeline (called once per process with `threads=`); tests point it at a stub."
    )
    preload_pipeline: bool = Field(
        True, description="Load the pipeline when a worker or the API starts rather than on "
        "the first job (the API uses it to validate jobs before queueing them)."
    )
    heartbeat_s: int = Field(
        5, description="A busy worker renews its job's lease this often (seconds)."
    )
    heartbeat_grace_s: int = Field(
        10, description="A job's lease lasts heartbeat_s + this; a job whose lease ran out "
        "(worker killed) is retried by another worker's maintenance pass."
    )
    maintenance_interval_s: int = Field(
        10, description="How often an idle worker runs RQ's registry maintenance (abandoned-job "
        "detection and retry)."
    )
    worker_ttl_s: int = Field(
        30, description="RQ worker TTL; an idle worker wakes every worker_ttl_s - 15 s (at "
        "least 1), so this also bounds how late maintenance runs on an idle worker."
    )

    # ---- uploads and scenes ----
    max_upload_bytes: int = Field(
        _SCENE_DEFAULTS.max_file_bytes, description="Largest scene upload (bytes); 413 past it."
    )
    scene_cache_dir: Path | None = Field(
        None, description="Scene cache (blob store) directory, shared by the API and every "
        "worker. Default: `GOALMOTION_CACHE_DIR`/scenes."
    )
    upload_dir: Path | None = Field(
        None, description="Where uploads are spooled while they stream in. Default: the scene "
        "cache's tmp/ folder (same filesystem, so nothing is copied twice)."
    )
    scene_lru: int = Field(8, description="Loaded scenes the API keeps for job validation.")

    # ---- HTTP ----
    host: str = Field("127.0.0.1", description="Address `goalmotion serve` binds.")
    port: int = Field(8000, description="Port `goalmotion serve` binds.")
    web_dir: Path = Field(
        PROJECT_ROOT / "clients" / "web" / "dist",
        description="Built web client served at / when the folder exists.",
    )
    sse_heartbeat_s: float = Field(
        15.0, description="An idle event stream sends a comment line this often."
    )

    def scene_config(self) -> SceneConfig:
        return SceneConfig(max_file_bytes=self.max_upload_bytes)

    def scene_root(self) -> Path:
        if self.scene_cache_dir is not None:
            return self.scene_cache_dir
        from models.settings import get_settings

        return get_settings().cache_dir / "scenes"


@lru_cache
def get_service_settings() -> ServiceSettings:
    return ServiceSettings()

"""API settings, from environment variables (prefix `GOALMOTION_`): the settings the API shares
with the workers (`jobs.settings.JobSettings`: Redis, queues, job limits, the pipeline, the
scene cache) plus those only the HTTP side reads (idempotency, backpressure, uploads, HTTP).

Read once by the CLI (`goalmotion serve`) and passed into `create_app`; nothing else in
`service/` reads the environment. Every field is documented here or in `jobs/settings.py`, and
in the README; `goalmotion serve --help` names the command-line options.
"""

from functools import lru_cache
from pathlib import Path

from pydantic import Field, SecretStr

from jobs.settings import JobSettings
from models.scene.config import SceneConfig
from models.settings import PROJECT_ROOT

_SCENE_DEFAULTS = SceneConfig()


class ServiceSettings(JobSettings):
    # ---- jobs ----
    idempotency_ttl_s: int = Field(
        24 * 3600, description="How long an `Idempotency-Key` maps to the job it created."
    )
    max_queued_jobs: int = Field(
        1000, description="POST /v1/jobs answers 503 while this many jobs wait in the queue."
    )

    max_jobs_in_flight: int = Field(
        8,
        description="Jobs one API key may have queued or running; POST /v1/jobs answers 429 "
        "(with Retry-After) past it.",
    )
    max_frame_samples: int = Field(
        1440,
        description="Largest frames x samples of one job (e.g. 360 frames x 4 samples); 422 "
        "past it.",
    )

    mesh_parsers: int = Field(
        2,
        ge=1,
        description="Uploads parsed at once, each in its own child process (service/parsing.py).",
    )
    exporters: int = Field(
        2,
        ge=1,
        description="glTF / BVH / npz downloads written at once, each in its own child process "
        "(service/exports.py).",
    )

    # ---- access ----
    api_keys: SecretStr | None = Field(
        None,
        description="API keys as `name=key` pairs separated by commas. Hashed at start-up "
        "(only the SHA-256 digests are kept). With keys here or in `api_keys_file` every "
        "route but /healthz and /readyz needs `Authorization: Bearer <key>`; with none the "
        "service is open to whoever reaches its port, and says so at start-up.",
    )
    api_keys_file: Path | None = Field(
        None,
        description="A file of `name sha256-hex-digest` lines, one per key (`goalmotion keys "
        "new NAME --file F` makes a key and appends its line); read at start-up.",
    )
    cors_origins: list[str] = Field(
        [],
        description="Origins other than the service's own that browsers may call the API "
        "from (JSON list, e.g. '[\"https://app.example\"]'). Default: none - the web client "
        "served at / needs no CORS.",
    )
    max_request_bytes: int = Field(
        1 << 20, description="Largest request body other than a scene upload (bytes); 413 past it."
    )

    # ---- uploads ----
    max_uploads_per_hour: int = Field(
        60,
        description="Scene uploads (and sample-scene registrations) one API key may make per "
        "UTC hour; 429 (with Retry-After) past it.",
    )
    max_upload_bytes: int = Field(
        _SCENE_DEFAULTS.max_file_bytes, description="Largest scene upload (bytes); 413 past it."
    )
    upload_dir: Path | None = Field(
        None,
        description="Where uploads are spooled while they stream in. Default: the scene "
        "cache's tmp/ folder (same filesystem, so nothing is copied twice).",
    )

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


@lru_cache
def get_service_settings() -> ServiceSettings:
    return ServiceSettings()

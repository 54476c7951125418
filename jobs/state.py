"""The service's own Redis data: key names, job and scene records, event streams, results,
idempotency keys and metric aggregates.

RQ carries the work (queue, started registry, retries); what clients read lives under
`<key_prefix>:` in plain Redis types, so a status poll is one HGETALL:

| key | type | what |
|---|---|---|
| `p:job:<id>` | hash | job record: status, progress, metrics, error, request (JSON fields) |
| `p:job:<id>:events` | stream | SSE events (`event`, `data`); stream ids are SSE ids |
| `p:job:<id>:result:<i>` | string | motion JSON of sample i (best first), zlib-compressed |
| `p:gone:<id>` | string | tombstone of an expired job (410 instead of 404) |
| `p:idem:<sha256>` | hash | Idempotency-Key -> job id and request hash |
| `p:scene:<id>` | hash | scene record: status processing / ready / failed, summary, error, shared |
| `p:scene:<id>:owners` | set | owners (API key names) of an uploaded scene |
| `p:owner:<name>:jobs` | sorted set | an owner's job ids by creation time (listing) |
| `p:owner:<name>:scenes` | set | the scenes an owner uploaded (listing) |
| `p:owner:<name>:active` | sorted set | an owner's jobs that may still be in flight (limit) |
| `p:owner:<name>:uploads:<hour>` | string | an owner's scene uploads in that UTC hour (limit) |
| `p:stats:jobs` | hash | counts of jobs finished by state |
| `p:hist:<name>` | hash | histogram buckets (`le:<bound>`), `sum`, `count` (Prometheus) |

The API reads and writes with `redis.asyncio`, workers with the sync client; both go through the
helpers here so that the layout is defined once. Times are UNIX seconds (floats).
"""

from __future__ import annotations

import hashlib
import json
import time
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from redis.typing import EncodableT, FieldT

    # what HSET mapping= / XADD fields take (redis-py's key type is the whole FieldT union,
    # and Mapping is invariant in its key, so a dict[str, str] does not pass)
    RedisFields = dict[FieldT, EncodableT]

JOB_STATES = ("queued", "running", "succeeded", "failed", "canceled")
TERMINAL = frozenset({"succeeded", "failed", "canceled"})
TERMINAL_EVENTS = TERMINAL
SCENE_STATES = ("processing", "ready", "failed")

JSON_FIELDS = frozenset(
    {
        "request",
        "error",
        "metrics",
        "seconds",
        "samples_metrics",
        "source",
        "bounds",
        "floor",
        "grid",
    }
)

HISTOGRAMS: dict[str, tuple[float, ...]] = {
    "job_seconds": (0.5, 1, 2, 5, 10, 20, 30, 60, 120, 300, 600),
    "queue_wait_seconds": (0.01, 0.05, 0.1, 0.5, 1, 5, 10, 30, 60, 300),
    "sampler_seconds:stage1": (0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60),
    "sampler_seconds:stage2": (0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60),
    "sampler_seconds:metrics": (0.01, 0.05, 0.1, 0.25, 0.5, 1, 2, 5),
}


@dataclass(frozen=True)
class Keys:
    prefix: str

    def job(self, job_id: str) -> str:
        return f"{self.prefix}:job:{job_id}"

    def events(self, job_id: str) -> str:
        return f"{self.prefix}:job:{job_id}:events"

    def result(self, job_id: str, sample: int) -> str:
        return f"{self.prefix}:job:{job_id}:result:{sample}"

    def gone(self, job_id: str) -> str:
        return f"{self.prefix}:gone:{job_id}"

    def idempotency(self, key: str, owner: str = "") -> str:
        digest = hashlib.sha256(f"{owner}\n{key}".encode()).hexdigest()
        return f"{self.prefix}:idem:{digest}"

    def scene(self, scene_id: str) -> str:
        return f"{self.prefix}:scene:{scene_id}"

    def scene_owners(self, scene_id: str) -> str:
        return f"{self.prefix}:scene:{scene_id}:owners"

    def owner_jobs(self, owner: str) -> str:
        return f"{self.prefix}:owner:{owner}:jobs"

    def owner_scenes(self, owner: str) -> str:
        return f"{self.prefix}:owner:{owner}:scenes"

    def owner_active(self, owner: str) -> str:
        return f"{self.prefix}:owner:{owner}:active"

    def owner_uploads(self, owner: str, hour: int) -> str:
        return f"{self.prefix}:owner:{owner}:uploads:{hour}"

    def stats(self) -> str:
        return f"{self.prefix}:stats:jobs"

    def hist(self, name: str) -> str:
        return f"{self.prefix}:hist:{name}"


# ------------------------------------------------------------------------------ encoding
def encode_fields(fields: dict[str, Any]) -> RedisFields:
    """Hash fields as strings: JSON for structured ones, repr-free str for scalars."""
    out: RedisFields = {}
    for k, v in fields.items():
        if v is None:
            continue
        if k in JSON_FIELDS or isinstance(v, dict | list):
            out[k] = json.dumps(v, separators=(",", ":"))
        elif isinstance(v, bool):
            out[k] = "1" if v else "0"
        else:
            out[k] = str(v)
    return out


_FLOATS = frozenset({"created_at", "started_at", "finished_at", "enqueued_at"})
_INTS = frozenset({"step", "total", "attempts", "samples", "triangles"})


def decode_record(raw: dict) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in raw.items():
        k = k.decode() if isinstance(k, bytes) else k
        v = v.decode() if isinstance(v, bytes) else v
        if k in JSON_FIELDS:
            out[k] = json.loads(v)
        elif k in _FLOATS:
            out[k] = float(v)
        elif k in _INTS:
            out[k] = int(v)
        else:
            out[k] = v
    return out


def text(value: bytes | str) -> str:
    """A Redis reply as str. The clients are made without `decode_responses`, so replies are
    bytes; redis-py types them `bytes | str`."""
    return value.decode() if isinstance(value, bytes) else value


def encode_motion(motion: dict) -> bytes:
    return zlib.compress(json.dumps(motion, separators=(",", ":")).encode(), 3)


def decode_motion_bytes(blob: bytes) -> bytes:
    return zlib.decompress(blob)


def request_hash(body: dict) -> str:
    return hashlib.sha256(
        json.dumps(body, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def event_fields(event: str, data: dict) -> RedisFields:
    return {"event": event, "data": json.dumps(data, separators=(",", ":"))}


def now() -> float:
    return time.time()


# ------------------------------------------------------------------------------ histograms
def observe(pipe, keys: Keys, name: str, value: float) -> None:
    """Queue a histogram observation on a (sync or async) pipeline: cumulative buckets."""
    key = keys.hist(name)
    for bound in HISTOGRAMS[name]:
        if value <= bound:
            pipe.hincrby(key, f"le:{bound:g}", 1)
    pipe.hincrbyfloat(key, "sum", float(value))
    pipe.hincrby(key, "count", 1)


def read_histogram(raw: dict, name: str) -> tuple[list[tuple[str, float]], float, int]:
    """(buckets [(le, cumulative count)...,('+Inf', count)], sum, count) from a hash."""
    data = {(k.decode() if isinstance(k, bytes) else k): float(v) for k, v in raw.items()}
    count = int(data.get("count", 0))
    buckets = [(f"{b:g}", data.get(f"le:{b:g}", 0.0)) for b in HISTOGRAMS[name]]
    buckets.append(("+Inf", float(count)))
    return buckets, data.get("sum", 0.0), count

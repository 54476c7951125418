"""Scene errors: a machine-readable `code`, a `detail` a person can act on, an HTTP status hint.

The HTTP layer maps `status` onto the problem+json response (RFC 9457); the CLI prints
`code` and `detail`. Nothing here carries a stack trace to the user.
"""


class SceneError(Exception):
    """Base class; `code` is stable (clients switch on it), `detail` is for people."""

    code: str = "scene_error"
    status: int = 422

    def __init__(self, detail: str, **extra: object) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra

    def to_dict(self) -> dict[str, object]:
        return {"code": self.code, "status": self.status, "detail": self.detail, **self.extra}


# ---- upload problems (ingest) ----
class UnsupportedFormat(SceneError):
    code, status = "unsupported_format", 415


class FileTooLarge(SceneError):
    code, status = "file_too_large", 413


class ArchiveTooLarge(SceneError):
    code, status = "archive_too_large", 413


class InvalidArchive(SceneError):
    code = "invalid_archive"


class Unreadable(SceneError):
    code = "unreadable"


class EmptyScene(SceneError):
    code = "empty"


class NonFinite(SceneError):
    code = "non_finite"


class TooManyTriangles(SceneError):
    code, status = "too_many_triangles", 413


class TooLarge(SceneError):
    code = "too_large"


class TooSmall(SceneError):
    code = "too_small"


class InvalidParameter(SceneError):
    code = "invalid_parameter"


# ---- query problems (job validation) ----
class _WithReason(SceneError):
    def __init__(self, detail: str, reason: str, **extra: object) -> None:
        super().__init__(detail, reason=reason, **extra)
        self.reason = reason


class InvalidStart(_WithReason):
    """A start position that is outside the scene, inside furniture or off the floor; `reason`
    is one of outside_scene, inside_obstacle, no_floor, too_close."""

    code = "invalid_start"


class Unreachable(_WithReason):
    """A goal with no suggestive path; `reason` is one of outside_scene, inside_obstacle,
    too_high, enclosed, no_path, no_standing_spot."""

    code = "unreachable_goal"


class CacheCorrupt(SceneError):
    """A cache entry whose checksum or layout does not match; the cache rebuilds it."""

    code, status = "cache_corrupt", 500

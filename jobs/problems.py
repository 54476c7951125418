"""RFC 9457 problem JSON, built in one place: the API's error answers (`service.problems`) and
the `error` a worker records on a failed job or scene build have the same shape."""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

TYPE_BASE = "https://goalmotion.dev/problems/"

_TITLES = {413: "Content Too Large", 422: "Unprocessable Content"}  # RFC 9110 names


def status_title(status: int) -> str:
    """The HTTP reason phrase of a status (RFC 9110 names)."""
    return _TITLES.get(status) or HTTPStatus(status).phrase


def problem_body(
    status: int, code: str, detail: str, *, title: str | None = None, **extra: Any
) -> dict[str, Any]:
    """`type`, `title` (the HTTP reason phrase unless given), `status`, `detail`, `code`, then
    the `extra` members that are not None (`instance`, `field`, `errors`, ...)."""
    body: dict[str, Any] = {
        "type": TYPE_BASE + code,
        "title": title or status_title(status),
        "status": status,
        "detail": detail,
        "code": code,
    }
    body.update({k: v for k, v in extra.items() if v is not None})
    return body

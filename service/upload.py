"""Streamed multipart upload: the request body goes through python-multipart's push parser
straight into a spool file, counting bytes, so an upload past the limit is refused (413) as soon
as it crosses it and nothing is held in memory. The file's format is checked from its name as
soon as the part's headers arrive (415), before its bytes are read.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request
from python_multipart.multipart import MultipartParser, parse_options_header

from models.scene.ingest import SUPPORTED
from service.problems import ProblemError

MAX_FIELD_BYTES = 1024
MULTIPART_SLACK = 64 * 1024  # headers and boundaries on top of the file itself


@dataclass
class Upload:
    folder: Path
    path: Path | None = None
    filename: str | None = None
    size: int = 0
    fields: dict[str, str] = field(default_factory=dict)

    def cleanup(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _safe_name(name: str) -> str:
    base = Path(name.replace("\\", "/")).name
    base = re.sub(r"[^A-Za-z0-9._ -]+", "_", base).strip(" .") or "upload"
    return base[:120]


def _too_large(limit: int) -> ProblemError:
    return ProblemError(413, "file_too_large",
                        f"the upload is larger than the limit of {limit:,} bytes")


async def receive_upload(request: Request, spool_dir: Path, max_bytes: int) -> Upload:
    """Parse a multipart/form-data body; the file part must be named `file`."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data":
        raise ProblemError(415, "unsupported_media_type",
                           "send multipart/form-data with the mesh in the field `file` "
                           "(e.g. curl -F file=@scene.glb)")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ProblemError(400, "bad_request", "the multipart Content-Type has no boundary")
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > max_bytes + MULTIPART_SLACK:
        raise _too_large(max_bytes)

    spool_dir.mkdir(parents=True, exist_ok=True)
    up = Upload(Path(tempfile.mkdtemp(prefix="upload-", dir=spool_dir)))
    state: dict = {"headers": {}, "hname": b"", "hvalue": b"", "kind": None, "buf": None,
                   "name": None, "fh": None}

    def on_part_begin() -> None:
        state.update(headers={}, kind=None, buf=None, name=None)

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["hname"] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["hvalue"] += data[start:end]

    def on_header_end() -> None:
        state["headers"][state["hname"].lower()] = state["hvalue"]
        state["hname"], state["hvalue"] = b"", b""

    def on_headers_finished() -> None:
        _, disp = parse_options_header(state["headers"].get(b"content-disposition", b""))
        name = disp.get(b"name", b"").decode("utf-8", "replace")
        filename = disp.get(b"filename")
        state["name"] = name
        if name == "file":
            if up.path is not None:
                raise ProblemError(422, "validation_error", "send one file in the field `file` "
                                   "(several meshes go in one .zip)", field="file")
            fname = _safe_name(filename.decode("utf-8", "replace") if filename else "upload")
            suffix = Path(fname).suffix.lower()
            if suffix not in SUPPORTED:
                raise ProblemError(415, "unsupported_format",
                                   f"{fname}: unsupported format {suffix or '(none)'}; supported:"
                                   f" {', '.join(SUPPORTED)} (glTF with its .bin / textures as "
                                   "a .zip)", field="file")
            up.filename = fname
            up.path = up.folder / fname
            state["fh"] = up.path.open("wb")
            state["kind"] = "file"
        else:
            state["kind"], state["buf"] = "field", bytearray()

    def on_part_data(data: bytes, start: int, end: int) -> None:
        n = end - start
        if state["kind"] == "file":
            up.size += n
            if up.size > max_bytes:
                raise _too_large(max_bytes)
            state["fh"].write(data[start:end])
        elif state["kind"] == "field":
            state["buf"] += data[start:end]
            if len(state["buf"]) > MAX_FIELD_BYTES:
                raise ProblemError(422, "validation_error",
                                   f"form field {state['name']!r} is too long", field=state["name"])

    def on_part_end() -> None:
        if state["kind"] == "file":
            state["fh"].close()
            state["fh"] = None
        elif state["kind"] == "field" and state["name"]:
            up.fields[state["name"]] = bytes(state["buf"]).decode("utf-8", "replace")

    parser = MultipartParser(boundary, {
        "on_part_begin": on_part_begin, "on_part_data": on_part_data,
        "on_part_end": on_part_end, "on_header_field": on_header_field,
        "on_header_value": on_header_value, "on_header_end": on_header_end,
        "on_headers_finished": on_headers_finished,
    })
    try:
        async for chunk in request.stream():
            parser.write(chunk)
        parser.finalize()
    except ProblemError:
        _close(state)
        up.cleanup()
        raise
    except Exception as exc:  # malformed multipart
        _close(state)
        up.cleanup()
        raise ProblemError(400, "bad_request", f"the multipart body is malformed ({exc})") \
            from None
    _close(state)
    if up.path is None:
        up.cleanup()
        raise ProblemError(422, "validation_error", "the form has no field `file` with the mesh",
                           field="file")
    return up


def _close(state: dict) -> None:
    if state.get("fh") is not None:
        state["fh"].close()
        state["fh"] = None

"""Streamed multipart upload: the request body goes through python-multipart's push parser
straight into spool files, counting bytes, so an upload past the limit is refused (413) as soon
as it crosses it and nothing is held in memory. Each file's format is checked from its name as
soon as the part's headers arrive (415), before its bytes are read.

The field `file` may repeat: a mesh with the files it references (a glTF's .bin buffers and
textures). Each part is written under its file name inside the upload folder; a name may carry
a relative folder (`textures/wood.jpg`), but one with `..` or an absolute path is refused (422),
so nothing is written outside the folder.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from fastapi import Request
from python_multipart.multipart import MultipartParser, parse_options_header

from models.scene.formats import SIDE_FORMATS, SUPPORTED
from service.problems import ProblemError

MAX_FIELD_BYTES = 1024
MULTIPART_SLACK = 64 * 1024  # headers and boundaries on top of the file itself
MAX_NAME_DEPTH = 8  # folders in a part's file name


@dataclass
class Upload:
    folder: Path
    files: list[Path] = field(default_factory=list)  # in the order they came
    size: int = 0  # bytes of all files
    fields: dict[str, str] = field(default_factory=dict)

    def cleanup(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _safe_component(part: str) -> str:
    part = re.sub(r'[\x00-\x1f\x7f<>:"|?*]+', "_", part).strip(" ")
    if len(part) > 120:
        stem, dot, ext = part.rpartition(".")
        part = (stem[: 119 - len(ext)] + dot + ext) if dot and len(ext) < 16 else part[:120]
    return part or "upload"


def safe_relative_name(name: str) -> PurePosixPath:
    """A part's file name as a relative path inside the upload folder: backslashes are folder
    separators, `.` and empty parts dropped, odd characters replaced; a name that is absolute
    or has a `..` part is refused (422)."""
    raw = name.replace("\\", "/")
    parts = [_safe_component(p) for p in raw.split("/") if p.strip(" ") not in ("", ".")]
    if raw.startswith("/") or re.match(r"^[A-Za-z]:", raw) or ".." in parts:
        raise ProblemError(
            422,
            "validation_error",
            f"file name {name!r} is absolute or has a "
            "`..` part: send names relative to the mesh (e.g. textures/wood.jpg) "
            "or just base names",
            field="file",
        )
    if len(parts) > MAX_NAME_DEPTH:
        raise ProblemError(
            422,
            "validation_error",
            f"file name {name!r} has more than {MAX_NAME_DEPTH} folders",
            field="file",
        )
    return PurePosixPath(*parts) if parts else PurePosixPath("upload")


def _too_large(limit: int) -> ProblemError:
    return ProblemError(
        413, "file_too_large", f"the upload is larger than the limit of {limit:,} bytes"
    )


async def receive_upload(
    request: Request, spool_dir: Path, max_bytes: int, max_files: int = 2000
) -> Upload:
    """Parse a multipart/form-data body; the file parts are named `file` (one or more, at most
    `max_files`, `max_bytes` in all)."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data":
        raise ProblemError(
            415,
            "unsupported_media_type",
            "send multipart/form-data with the mesh in the field `file` "
            "(e.g. curl -F file=@scene.glb)",
        )
    boundary = params.get(b"boundary")
    if not boundary:
        raise ProblemError(400, "bad_request", "the multipart Content-Type has no boundary")
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > max_bytes + MULTIPART_SLACK:
        raise _too_large(max_bytes)

    spool_dir.mkdir(parents=True, exist_ok=True)
    up = Upload(Path(tempfile.mkdtemp(prefix="upload-", dir=spool_dir)))
    state: dict = {
        "headers": {},
        "hname": b"",
        "hvalue": b"",
        "kind": None,
        "buf": None,
        "name": None,
        "fh": None,
    }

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
            if len(up.files) >= max_files:
                raise ProblemError(
                    413,
                    "too_many_files",
                    f"the upload has more than {max_files:,} files; send a .zip",
                    field="file",
                )
            rel = safe_relative_name(filename.decode("utf-8", "replace") if filename else "upload")
            suffix = rel.suffix.lower()
            if suffix not in SUPPORTED and suffix not in SIDE_FORMATS:
                raise ProblemError(
                    415,
                    "unsupported_format",
                    f"{rel.name}: unsupported format {suffix or '(none)'}; "
                    f"supported: {', '.join(SUPPORTED)}, with a glTF's .bin and "
                    f"textures ({', '.join(SIDE_FORMATS)}) as more `file` parts "
                    "or in the .zip",
                    field="file",
                )
            path = up.folder.joinpath(*rel.parts)
            if not path.resolve().is_relative_to(up.folder.resolve()):  # (safe_relative_name)
                raise ProblemError(
                    422,
                    "validation_error",
                    f"file name {rel.as_posix()!r} leaves the upload folder",
                    field="file",
                )
            if path in up.files:
                raise ProblemError(
                    422,
                    "validation_error",
                    f"two `file` parts are named {rel.as_posix()!r}",
                    field="file",
                )
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                state["fh"] = path.open("wb")
            except OSError:  # a folder of one name is a file of another
                raise ProblemError(
                    422,
                    "validation_error",
                    f"file name {rel.as_posix()!r} clashes with another part's",
                    field="file",
                ) from None
            up.files.append(path)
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
                raise ProblemError(
                    422,
                    "validation_error",
                    f"form field {state['name']!r} is too long",
                    field=state["name"],
                )

    def on_part_end() -> None:
        if state["kind"] == "file":
            state["fh"].close()
            state["fh"] = None
        elif state["kind"] == "field" and state["name"]:
            up.fields[state["name"]] = bytes(state["buf"]).decode("utf-8", "replace")

    parser = MultipartParser(
        boundary,
        {
            "on_part_begin": on_part_begin,
            "on_part_data": on_part_data,
            "on_part_end": on_part_end,
            "on_header_field": on_header_field,
            "on_header_value": on_header_value,
            "on_header_end": on_header_end,
            "on_headers_finished": on_headers_finished,
        },
    )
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
        raise ProblemError(400, "bad_request", f"the multipart body is malformed ({exc})") from None
    _close(state)
    if not up.files:
        up.cleanup()
        raise ProblemError(
            422, "validation_error", "the form has no field `file` with the mesh", field="file"
        )
    return up


def _close(state: dict) -> None:
    if state.get("fh") is not None:
        state["fh"].close()
        state["fh"] = None

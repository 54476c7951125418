"""One cache entry as one file: named numpy arrays plus JSON metadata, memory-mappable.

Layout: `MAGIC` (8 bytes) | header length (uint64 LE) | header JSON | zero padding | arrays, each
at a 64-byte aligned offset | sha256 digest (32 bytes) of everything before it. The header lists
each array's dtype, shape and offset. Reading checks the magic, the size and the digest (a
truncated or corrupted file raises `CacheCorrupt`) and then maps every array read-only with
`np.memmap`, so a job touches only the pages it uses. One file per entry keeps the blob store a
plain key -> bytes mapping that object storage can implement.
"""

import hashlib
import json
import os
import struct
from pathlib import Path

import numpy as np

from models.scene.errors import CacheCorrupt

MAGIC = b"GMSCENE1"
_ALIGN = 64
_DIGEST = 32


def write_container(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> int:
    """Write `arrays` and `meta` to `path` (fsynced); returns the file size."""
    specs, offset = {}, 0
    for name, arr in arrays.items():
        arr = np.ascontiguousarray(arr)
        specs[name] = {"dtype": arr.dtype.str, "shape": list(arr.shape), "offset": offset}
        offset += -(-arr.nbytes // _ALIGN) * _ALIGN
    header = json.dumps({"meta": meta, "arrays": specs}, sort_keys=True).encode()
    start = -(-(len(MAGIC) + 8 + len(header)) // _ALIGN) * _ALIGN
    h = hashlib.sha256()
    with open(path, "wb") as f:

        def put(b: bytes) -> None:
            h.update(b)
            f.write(b)

        put(MAGIC + struct.pack("<Q", len(header)) + header)
        put(b"\0" * (start - len(MAGIC) - 8 - len(header)))
        for arr in arrays.values():
            data = np.ascontiguousarray(arr).tobytes()
            put(data)
            put(b"\0" * (-len(data) % _ALIGN))
        f.write(h.digest())
        f.flush()
        os.fsync(f.fileno())
    return path.stat().st_size


def read_container(path: Path, verify: bool = True) -> tuple[dict[str, np.ndarray], dict]:
    """Map the arrays of a container read-only; raise `CacheCorrupt` on any mismatch."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MAGIC) + 8)
        if len(head) < len(MAGIC) + 8 or head[: len(MAGIC)] != MAGIC:
            raise CacheCorrupt(f"{path.name}: not a scene container (bad magic)")
        (n,) = struct.unpack("<Q", head[len(MAGIC) :])
        if len(MAGIC) + 8 + n + _DIGEST > size:
            raise CacheCorrupt(f"{path.name}: truncated header")
        header_bytes = f.read(n)
        if verify:
            h = hashlib.sha256(head + header_bytes)
            remaining = size - _DIGEST - len(head) - n
            while remaining > 0:
                block = f.read(min(remaining, 1 << 22))
                if not block:
                    break
                h.update(block)
                remaining -= len(block)
            if remaining != 0 or f.read(_DIGEST) != h.digest():
                raise CacheCorrupt(f"{path.name}: checksum mismatch (corrupted or truncated)")
    try:
        header = json.loads(header_bytes)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CacheCorrupt(f"{path.name}: unreadable header") from None
    start = -(-(len(MAGIC) + 8 + n) // _ALIGN) * _ALIGN
    arrays = {}
    for name, spec in header["arrays"].items():
        dtype, shape = np.dtype(spec["dtype"]), tuple(spec["shape"])
        end = start + spec["offset"] + dtype.itemsize * int(np.prod(shape))
        if end > size - _DIGEST:
            raise CacheCorrupt(f"{path.name}: array {name} runs past the end of the file")
        if int(np.prod(shape)) == 0:
            arrays[name] = np.zeros(shape, dtype)
            continue
        arrays[name] = np.memmap(
            path, dtype=dtype, mode="r", offset=start + spec["offset"], shape=shape
        )
    return arrays, header["meta"]

"""Blob store: content-addressed key -> bytes, the cache's storage seam.

`BlobStore` is the interface the scene cache needs; `LocalBlobStore` is the default (a directory
on the worker's disk). An object-storage implementation (S3-compatible: `put` = PutObject of the
staged file, `fetch` = GetObject into a local directory, `touch` = a metadata copy or a no-op
with lifecycle rules doing the eviction) can replace it when workers span machines; `fetch`
always returns a local path so that entries can be memory-mapped.

Local semantics: writes go to a temporary file in the store's own `tmp/` (same filesystem) and
are published with `os.replace`, which is atomic; two writers of the same key both publish a
complete file and the last rename wins, so readers only ever see whole entries (a reader that
mapped the earlier file keeps its inode). A size budget is enforced after each put by deleting
the least recently used entries (use = fetch, recorded as the file's mtime).
"""

import contextlib
import os
import time
import uuid
from pathlib import Path
from typing import Protocol, runtime_checkable


@runtime_checkable
class BlobStore(Protocol):
    def fetch(self, key: str) -> Path | None:
        """A local, readable path holding the blob, or None if absent; marks it used."""

    def staging_path(self, key: str) -> Path:
        """A fresh local path to write a blob to before `put`."""

    def put(self, key: str, staged: Path) -> Path:
        """Publish the staged file under `key` atomically (the staged file is consumed)."""

    def delete(self, key: str) -> None:
        """Remove the blob if present."""

    def keys(self) -> list[str]:
        """All keys present."""


class LocalBlobStore:
    """Blobs as files `root/blobs/<key[:2]>/<key>` with an LRU size budget."""

    def __init__(self, root: Path, budget_bytes: int) -> None:
        self.root = Path(root)
        self.budget_bytes = budget_bytes
        (self.root / "blobs").mkdir(parents=True, exist_ok=True)
        (self.root / "tmp").mkdir(parents=True, exist_ok=True)
        self._clean_staging(max_age_s=3600.0)

    def _clean_staging(self, max_age_s: float) -> None:
        """Drop staged files that a crashed writer left behind."""
        now = time.time()
        for p in (self.root / "tmp").glob("*.part"):
            with contextlib.suppress(FileNotFoundError):
                if now - p.stat().st_mtime > max_age_s:
                    p.unlink()

    def _path(self, key: str) -> Path:
        if not key or not all(c in "0123456789abcdef" for c in key):
            raise ValueError(f"blob keys are lowercase hex digests, not {key!r}")
        return self.root / "blobs" / key[:2] / key

    def fetch(self, key: str) -> Path | None:
        path = self._path(key)
        try:
            os.utime(path)  # last use, for LRU
        except FileNotFoundError:
            return None
        return path

    def staging_path(self, key: str) -> Path:
        return self.root / "tmp" / f"{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part"

    def put(self, key: str, staged: Path) -> Path:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged, path)
        self.evict(keep=key)
        return path

    def delete(self, key: str) -> None:
        self._path(key).unlink(missing_ok=True)

    def keys(self) -> list[str]:
        return sorted(p.name for p in (self.root / "blobs").glob("*/*") if p.is_file())

    def size_bytes(self) -> int:
        return sum(s for _, _, s in self._entries())

    def _entries(self) -> list[tuple[float, Path, int]]:
        out = []
        for p in (self.root / "blobs").glob("*/*"):
            try:
                st = p.stat()
            except FileNotFoundError:  # evicted by another process meanwhile
                continue
            out.append((st.st_mtime, p, st.st_size))
        return out

    def evict(self, keep: str | None = None) -> list[str]:
        """Delete least recently used blobs until the store fits its budget."""
        entries = sorted(self._entries(), key=lambda e: e[0])
        total = sum(s for _, _, s in entries)
        removed = []
        for _, p, s in entries:
            if total <= self.budget_bytes:
                break
            if p.name == keep:
                continue
            p.unlink(missing_ok=True)
            total -= s
            removed.append(p.name)
        return removed

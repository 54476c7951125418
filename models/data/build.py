"""`goalmotion data build`: every CMU take -> one cached array file of clips on our skeleton.

Takes in both `mb/` and `daz/` are built once, from `mb/` (its skeleton is the subject's own;
the daz conversion puts every subject on one generic figure). The cache lives in
`<cache_dir>/dataset/<key>/` where the key hashes the input files, the split file and
BUILD_VERSION, so it is rebuilt only when an input changes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from models.data.clips import FPS, Clip, load_clip
from models.data.contacts import foot_contacts
from models.data.index import TakeInfo, read_index
from models.data.split import SPLIT_FILE, load_split, split_of
from models.rotations import matrix_to_6d

BUILD_VERSION = "4"


@dataclass(frozen=True)
class TakeFile:
    name: str
    path: Path
    source_dir: str  # "mb" | "daz"


def list_takes(mocap_dir: Path) -> list[TakeFile]:
    """All takes, mb preferred over daz for takes that exist in both."""
    mb = {p.stem: p for p in sorted((mocap_dir / "mb").glob("*/*.bvh"))}
    daz = {p.stem: p for p in sorted((mocap_dir / "daz").glob("*/*.bvh"))}
    out = [TakeFile(n, p, "mb") for n, p in mb.items()]
    out += [TakeFile(n, p, "daz") for n, p in daz.items() if n not in mb]
    return sorted(out, key=lambda t: t.name)


def paired_takes(mocap_dir: Path) -> list[tuple[Path, Path]]:
    """(mb path, daz path) of the takes that exist in both conversions."""
    mb = {p.stem: p for p in (mocap_dir / "mb").glob("*/*.bvh")}
    daz = {p.stem: p for p in (mocap_dir / "daz").glob("*/*.bvh")}
    return [(mb[n], daz[n]) for n in sorted(mb.keys() & daz.keys())]


def cache_key(mocap_dir: Path) -> str:
    h = hashlib.sha256(BUILD_VERSION.encode())
    h.update(SPLIT_FILE.read_bytes())
    h.update((mocap_dir / "cmu-index.csv").read_bytes())
    for take in list_takes(mocap_dir):
        h.update(take.name.encode())
        with take.path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()[:16]


def _load(args: tuple[Path, TakeInfo]) -> Clip:
    return load_clip(*args)


@dataclass
class MotionData:
    """All clips, concatenated. Per-frame arrays index [starts[c] : starts[c] + lengths[c]]."""

    rot6d: np.ndarray  # (N, 22, 6) float32, local rotations
    root: np.ndarray  # (N, 3) float32
    positions: np.ndarray  # (N, 22, 3) float32
    contacts: np.ndarray  # (N, 4) bool: left/right ankle, left/right foot
    starts: np.ndarray  # (C,)
    lengths: np.ndarray  # (C,)
    offsets: np.ndarray  # (C, 22, 3) float32
    clips: list[dict]  # name, subject, source, category, tags, description, split, path
    build_seconds: float
    key: str

    def clip_arrays(self, c: int) -> dict[str, np.ndarray]:
        s, n = int(self.starts[c]), int(self.lengths[c])
        return {
            "rot6d": self.rot6d[s : s + n],
            "root": self.root[s : s + n],
            "positions": self.positions[s : s + n],
            "contacts": self.contacts[s : s + n],
            "offsets": self.offsets[c],
        }

    def clip_indices(self, split: str) -> list[int]:
        return [i for i, c in enumerate(self.clips) if c["split"] == split]


_ARRAYS = ("rot6d", "root", "positions", "contacts", "starts", "lengths", "offsets")


def build(mocap_dir: Path, cache_dir: Path, workers: int = 2, force: bool = False) -> MotionData:
    """Build (or load from the cache) the whole dataset."""
    key = cache_key(mocap_dir)
    folder = cache_dir / "dataset" / key
    if not force and (folder / "meta.json").exists():
        return load(folder)
    t0 = time.perf_counter()
    index = read_index(mocap_dir / "cmu-index.csv")
    split = load_split()
    takes = list_takes(mocap_dir)
    jobs = [(t.path, index[t.name]) for t in takes]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            clips = list(pool.map(_load, jobs, chunksize=2))
    else:
        clips = [_load(j) for j in jobs]
    rot6d, root, pos, contacts, offsets, metas = [], [], [], [], [], []
    for clip in clips:
        rot6d.append(matrix_to_6d(torch.from_numpy(clip.local_rot)).numpy().astype(np.float32))
        root.append(clip.root_translation.astype(np.float32))
        pos.append(clip.positions.astype(np.float32))
        contacts.append(foot_contacts(clip.positions, FPS))
        offsets.append(clip.offsets.astype(np.float32))
        metas.append(
            {
                "name": clip.name,
                "subject": clip.info.subject,
                "source": clip.source,
                "category": clip.info.category,
                "tags": list(clip.info.tags),
                "description": clip.info.description,
                "split": split_of(clip.name, split),
                "path": str(Path(clip.path).relative_to(mocap_dir)),
                "frames": clip.frames,
            }
        )
    lengths = np.array([len(r) for r in root])
    data = MotionData(
        rot6d=np.concatenate(rot6d),
        root=np.concatenate(root),
        positions=np.concatenate(pos),
        contacts=np.concatenate(contacts),
        starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]),
        lengths=lengths,
        offsets=np.stack(offsets),
        clips=metas,
        build_seconds=time.perf_counter() - t0,
        key=key,
    )
    save(data, folder)
    return data


def save(data: MotionData, folder: Path) -> None:
    """Write atomically: into a temp folder beside the target, then rename."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tmp-"))
    for name in _ARRAYS:
        np.save(tmp / f"{name}.npy", getattr(data, name))
    meta = {
        "clips": data.clips,
        "build_seconds": data.build_seconds,
        "key": data.key,
        "fps": FPS,
        "build_version": BUILD_VERSION,
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    if folder.exists():  # a forced rebuild replaces the old entry
        old = folder.with_name(f".old-{folder.name}-{os.getpid()}")
        os.rename(folder, old)
        shutil.rmtree(old)
    try:
        os.rename(tmp, folder)
    except OSError:  # another process won the race: keep theirs
        shutil.rmtree(tmp)


def load(folder: Path) -> MotionData:
    meta = json.loads((folder / "meta.json").read_text())
    arrays = {n: np.load(folder / f"{n}.npy", mmap_mode="r") for n in _ARRAYS}
    return MotionData(
        **arrays, clips=meta["clips"], build_seconds=meta["build_seconds"], key=meta["key"]
    )

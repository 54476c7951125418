"""The scene cache: container layout and checksum, atomic publication under concurrent builds,
corruption and truncation detected and rebuilt, LRU eviction, memory-mapped loading."""

import multiprocessing as mp
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.container import read_container, write_container
from models.scene.errors import CacheCorrupt
from models.scene.store import BlobStore, LocalBlobStore


def test_container_round_trip_is_memory_mapped(tmp_path):
    arrays = {
        "a": np.arange(10, dtype=np.float16).reshape(2, 5),
        "b": np.ones((3, 3), np.int32),
        "empty": np.zeros((0, 3), np.float32),
    }
    write_container(tmp_path / "c", arrays, {"hello": [1, 2]})
    got, meta = read_container(tmp_path / "c")
    assert meta == {"hello": [1, 2]}
    assert isinstance(got["a"], np.memmap) and not got["a"].flags.writeable
    for k, v in arrays.items():
        np.testing.assert_array_equal(got[k], v)
        assert got[k].dtype == v.dtype


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty", "magic"])
def test_damaged_containers_are_detected(tmp_path, damage):
    path = tmp_path / "c"
    write_container(path, {"x": np.arange(1000, dtype=np.float32)}, {"k": 1})
    raw = bytearray(path.read_bytes())
    if damage == "flip":
        raw[len(raw) // 2] ^= 0x40
    elif damage == "truncate":
        raw = raw[: len(raw) - 100]
    elif damage == "empty":
        raw = bytearray()
    else:
        raw[:4] = b"XXXX"
    path.write_bytes(bytes(raw))
    with pytest.raises(CacheCorrupt):
        read_container(path)


def test_get_or_build_hits_and_loads_by_key(box_file, fast_config, tmp_path):
    cache = SceneCache.local(tmp_path / "cache", fast_config)
    assert isinstance(cache.store, BlobStore)
    scene, hit = cache.get_or_build(box_file)
    assert not hit
    again, hit = cache.get_or_build(box_file)
    assert hit and again.key == scene.key
    loaded = cache.load(scene.key)
    assert isinstance(loaded.arrays["sdf"], np.memmap) and loaded.arrays["sdf"].dtype == np.float16
    np.testing.assert_array_equal(loaded.grid.values, scene.grid.values)
    assert cache.load("0" * 64) is None
    assert loaded.mesh.faces.shape[0] == scene.meta["triangles"] == 12


def test_a_file_ingested_before_is_served_by_its_digest_without_parsing(
    box_file, fast_config, tmp_path, monkeypatch
):
    import models.scene.ingest as ingest_module

    cache = SceneCache.local(tmp_path / "cache", fast_config)
    scene, _ = cache.get_or_build(box_file)
    real = ingest_module.ingest

    def refuse(*a, **k):
        raise AssertionError("parsed again")

    monkeypatch.setattr(ingest_module, "ingest", refuse)
    again, hit = cache.get_or_build(box_file)
    assert hit and again.key == scene.key
    with pytest.raises(AssertionError):  # another up axis is another scene: parsed
        cache.get_or_build(box_file, up_axis="z")
    moved = tmp_path / f"moved{box_file.suffix}"
    raw = box_file.read_bytes()
    moved.write_bytes(raw)
    assert cache.get_or_build(moved)[0].key == scene.key  # the bytes decide, not the name
    monkeypatch.setattr(ingest_module, "ingest", real)
    cache.store.delete(scene.key)  # the entry evicted: the alias leads nowhere, built again
    rebuilt, hit = cache.get_or_build(box_file)
    assert not hit and rebuilt.key == scene.key


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_corrupted_entry_is_rebuilt(box_file, fast_config, tmp_path, damage):
    cache = SceneCache.local(tmp_path / "cache", fast_config)
    scene, _ = cache.get_or_build(box_file)
    # The store only ever replaces entries (new inode), so live memory maps stay valid; this
    # test rewrites the file in place on purpose, so it keeps copies and drops the maps first.
    before = {k: np.array(v) for k, v in scene.arrays.items()}
    key = scene.key
    del scene
    path = cache.store.fetch(key)
    good = path.read_bytes()
    raw = bytearray(good)
    if damage == "flip":
        raw[len(raw) // 3] ^= 0x01
    else:
        raw = raw[: len(raw) // 2]
    path.write_bytes(bytes(raw))
    with pytest.raises(CacheCorrupt):
        cache.load(key)
    rebuilt, hit = cache.get_or_build(box_file)
    assert not hit
    read_container(cache.store.fetch(key))  # a valid entry again
    for name, arr in before.items():  # deterministic rebuild (only timings differ)
        np.testing.assert_array_equal(rebuilt.arrays[name], arr)
    assert len(good) == cache.store.fetch(key).stat().st_size


def _build_in_process(args) -> str:
    root, file, config_json, barrier = args
    config = SceneConfig.model_validate_json(config_json)
    cache = SceneCache.local(Path(root), config)
    barrier.wait()
    scene, _ = cache.get_or_build(Path(file))
    return scene.key


def test_two_processes_building_at_once_leave_one_valid_entry(box_file, fast_config, tmp_path):
    ctx = mp.get_context("spawn")
    root = tmp_path / "shared-cache"
    with ctx.Manager() as manager:
        barrier = manager.Barrier(2)
        args = [(str(root), str(box_file), fast_config.model_dump_json(), barrier)] * 2
        with ctx.Pool(2) as pool:
            keys = pool.map(_build_in_process, args)
    assert keys[0] == keys[1]
    store = LocalBlobStore(root, fast_config.cache_budget_bytes)
    assert store.keys() == [keys[0]]
    assert list((root / "tmp").iterdir()) == []  # nothing staged is left behind
    read_container(store.fetch(keys[0]))  # checksum passes


def test_concurrent_publication_never_shows_a_partial_entry(tmp_path):
    store = LocalBlobStore(tmp_path, budget_bytes=10**9)
    key = "ab" * 32
    payload = {"x": np.arange(200_000, dtype=np.float32)}
    seen, errors, stop = [], [], threading.Event()

    def reader() -> None:
        while not stop.is_set():
            path = store.fetch(key)
            if path is None:
                continue
            try:
                _, meta = read_container(path)
                seen.append(meta["writer"])
            except CacheCorrupt as exc:
                errors.append(exc)

    def writer(i: int) -> None:
        for j in range(5):
            staged = store.staging_path(key)
            write_container(staged, payload, {"writer": f"{i}.{j}"})
            store.put(key, staged)

    threads = [threading.Thread(target=reader)] + [
        threading.Thread(target=writer, args=(i,)) for i in range(3)
    ]
    for t in threads:
        t.start()
    for t in threads[1:]:
        t.join()
    stop.set()
    threads[0].join()
    assert not errors and seen
    assert store.keys() == [key]


def test_lru_eviction_keeps_the_budget_and_recent_entries(tmp_path):
    entry = 100_000
    store = LocalBlobStore(tmp_path, budget_bytes=int(2.5 * entry))
    keys = [f"{i:02x}" * 32 for i in range(4)]

    def put(key: str) -> None:
        staged = store.staging_path(key)
        staged.write_bytes(os.urandom(entry))
        store.put(key, staged)

    put(keys[0])
    put(keys[1])
    os.utime(store.fetch(keys[0]), (1, 1))  # make 0 old, then use it: it becomes recent
    os.utime(store.fetch(keys[1]), (2, 2))
    store.fetch(keys[0])
    put(keys[2])  # over budget: the least recently used (1) goes
    assert set(store.keys()) == {keys[0], keys[2]}
    put(keys[3])
    assert store.size_bytes() <= store.budget_bytes
    assert keys[3] in set(store.keys())


def test_the_newest_entry_is_kept_even_over_budget(box_file, tmp_path):
    config = SceneConfig(voxel_size_m=0.08, accuracy_points=500, cache_budget_bytes=1000)
    cache = SceneCache.local(tmp_path / "tiny", config)
    old = "cd" * 32
    staged = cache.store.staging_path(old)
    staged.write_bytes(b"x" * 500)
    cache.store.put(old, staged)
    scene, _ = cache.get_or_build(box_file)  # bigger than the whole budget
    assert cache.store.keys() == [scene.key]  # the older entry was evicted, the new one served

"""Shared fixtures. Tests that read ../shared/data skip when it is absent."""

from __future__ import annotations

import pytest

from models.settings import get_settings


@pytest.fixture(scope="session")
def settings():
    return get_settings()


@pytest.fixture(scope="session")
def mocap_dir(settings):
    path = settings.mocap_dir
    if not (path / "cmu-index.csv").exists():
        pytest.skip(f"CMU data not found at {path}")
    return path


@pytest.fixture(scope="session")
def take_index(mocap_dir):
    from models.data.index import read_index

    return read_index(mocap_dir / "cmu-index.csv")


@pytest.fixture(scope="session")
def dataset(mocap_dir, settings):
    from models.data.build import build

    return build(mocap_dir, settings.cache_dir)

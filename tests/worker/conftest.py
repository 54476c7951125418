"""Worker tests use the service tests' Redis, scene cache and API client fixtures."""

from tests.service.conftest import (  # noqa: F401 (fixtures)
    make_client,
    redis_url,
    room_file,
    scene_cache_dir,
    svc_settings,
)

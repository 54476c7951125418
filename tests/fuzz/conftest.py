"""The fuzz test reads the real room of the service tests."""

from tests.service.conftest import room_file  # noqa: F401 (fixture)

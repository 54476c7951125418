"""Which parts of ../shared/data this checkout has: tests that need one skip without it."""

import pytest

from models.settings import get_settings

BODY_DIR = get_settings().body_dir
HAS_BODY = (BODY_DIR / "3dobjs" / "base.obj").exists()
needs_body = pytest.mark.skipif(not HAS_BODY, reason=f"body data not found in {BODY_DIR}")

"""Shared fixtures: where ../shared/data is, and skips when it is absent.

Set ``ORIENT_REQUIRE_DATA=1`` (CI does) to turn those skips into failures,
so that a moved or renamed reference file cannot silently skip its tests.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("ORIENT_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared_path(*parts) -> Path:
    """Path into ../shared/data, skipping the test with a clear reason when
    the reference data is not there (a user's fresh clone has none)."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        reason = f"reference data not available: {p} (needs ../shared/data beside the repo)"
        if os.environ.get("ORIENT_REQUIRE_DATA"):
            pytest.fail(reason + "; ORIENT_REQUIRE_DATA is set, so this is a failure")
        pytest.skip(reason)
    return p


@pytest.fixture
def shared():
    return shared_path


#: Test modules that drive Blender (the bpy wheel): marked ``blender`` so CI
#: can rerun exactly these against the 4.2 LTS wheel (`pytest -m blender`).
BLENDER_MODULES = ("test_blender", "test_convert", "test_retarget", "test_export")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name.startswith(BLENDER_MODULES):
            item.add_marker(pytest.mark.blender)

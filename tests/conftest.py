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


# --------------------------------------------------------------- bpy 4.2 exit
# The bpy 4.2 wheel segfaults when the interpreter exits once a property with
# a Python callback has been registered in the process (the add-on's
# PropertyGroups, registered by test_blender_keying): SIGSEGV in
# PyGILState_Ensure <- bpy_class_free <- SpaceType::~SpaceType from libc's exit
# handlers, after every test passed and the summary was printed, so pytest
# would end with status 139 instead of its own.  On such a bpy (see
# orient_addon.convert.bpy_exit_crashes: the module, below 5.0; 5.0.1 exits
# cleanly) the session ends with pytest's real status via os._exit, after
# every other plugin's unconfigure has run.
_SESSION = {}


def pytest_sessionfinish(session, exitstatus):
    _SESSION["session"] = session


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    import sys

    session = _SESSION.get("session")
    if session is None or "bpy" not in sys.modules:
        return
    from orient_addon.convert import bpy_exit_crashes

    if not bpy_exit_crashes():
        return
    try:
        config.get_terminal_writer().flush()
    except Exception:  # noqa: BLE001 - best effort before leaving
        pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(int(session.exitstatus))

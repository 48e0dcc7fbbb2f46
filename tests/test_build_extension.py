"""tools/build_extension.py writes the generated manifest (wheels,
platforms, version) into the staging folder only: a build leaves the
tracked blender_manifest.toml untouched (the full build and install of the
zip is tests/test_blender_extension.py)."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("_orient_build_extension", ROOT / "tools" / "build_extension.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_manifest_goes_to_the_staging_folder(tmp_path):
    from core import __version__

    tool = _tool()
    tracked = (ROOT / "blender_manifest.toml").read_bytes()
    wheels = ["pyserial-3.5-py2.py3-none-any.whl", "scipy-9.9.9-cp311-cp311-win_amd64.whl"]
    dest = tmp_path / "blender_manifest.toml"
    assert tool.write_manifest(wheels, str(dest)) == __version__
    assert (ROOT / "blender_manifest.toml").read_bytes() == tracked          # the tree is left alone
    staged = tomllib.loads(dest.read_text(encoding="utf-8"))
    assert staged["wheels"] == [f"./wheels/{w}" for w in wheels]
    assert staged["platforms"] == list(tool.PLATFORMS)
    assert staged["version"] == __version__
    original = tomllib.loads(tracked.decode("utf-8"))
    for key in ("id", "name", "schema_version", "blender_version_min", "permissions", "build"):
        assert staged[key] == original[key]
    with pytest.raises(ValueError):
        tool.write_manifest(wheels, str(ROOT / "blender_manifest.toml"))
    assert (ROOT / "blender_manifest.toml").read_bytes() == tracked


def test_tracked_manifest_is_valid_on_its_own():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    for key in ("schema_version", "id", "version", "name", "tagline", "maintainer", "type",
                "blender_version_min", "license"):
        assert m.get(key), key
    assert m["id"] == "orient_mocap" and m["type"] == "add-on"

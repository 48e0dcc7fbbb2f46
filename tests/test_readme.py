"""Every command the README shows works as written (targets and subcommands)."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    lines = [ln.split("#")[0].strip() for b in blocks for ln in b.splitlines()]
    return [ln for ln in lines if ln]


def test_readme_shows_the_two_commands():
    cmds = _commands()
    assert "make demo" in cmds and "make test" in cmds


def test_readme_make_targets_exist():
    targets = {c.split()[1] for c in _commands() if c.startswith("make ")}
    assert targets
    for t in targets:
        r = subprocess.run(["make", "-n", t], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, f"make {t}: {r.stderr}"


def test_readme_orient_subcommands_exist():
    subs = {c.split()[1] for c in _commands() if c.startswith(".venv/bin/orient ")}
    assert subs
    for s in subs:
        r = subprocess.run([sys.executable, "-m", "core", s, "--help"], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, f"orient {s} --help failed: {r.stderr}"


def test_readme_files_it_names_exist():
    text = (ROOT / "README.md").read_text()
    for rel in set(re.findall(r"`((?:docs|scripts|bench)/[\w./-]+)`", text)):
        assert (ROOT / rel).exists(), f"README names {rel}, which does not exist"

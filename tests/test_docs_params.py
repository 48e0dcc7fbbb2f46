"""The parameters documented in docs/contact-tracker.md and
docs/orientation-filter.md are the code's: the tables are generated from
core.trackers.contact.ContactParams (tools/render_tracker_params.py) and from
core.orientation_filter.DEFAULTS and the OrientationFilter docstring
(tools/render_filter_params.py, both through tools/param_tables.py), and
must be up to date. Every reference page in docs/ (all but the generated
accuracy.md) stays short, names no issue numbers and links to pages that
exist; docs/architecture.md names every module."""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from core.trackers import tracker_parameters
from core.trackers.contact import ContactParams

ROOT = Path(__file__).resolve().parents[1]


def _tool(name="render_tracker_params"):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_contact_parameter_table_is_up_to_date():
    tool = _tool()
    text = (ROOT / "docs" / "contact-tracker.md").read_text(encoding="utf-8")
    assert tool.updated(text) == text, "run: .venv/bin/python tools/render_tracker_params.py"
    assert tool.main(["--check"]) == 0


def test_every_parameter_is_documented_once_with_unit_and_default():
    tool = _tool()
    table = tool.render()
    names = [f.name for f in fields(ContactParams)]
    assert names == list(tracker_parameters("contact"))            # the API the sidebar uses
    for f in fields(ContactParams):
        assert f.metadata["unit"] and f.metadata["doc"], f.name
        assert table.count(f"| `{f.name}` |") == 1, f.name
    # a changed default shows in the rendered table: it is read from the code
    assert "| `sigma_acc` | m/s² | `0.5` |" in table


def reference_pages():
    """Every reference page: each Markdown file directly in docs/ but the
    generated accuracy table (docs/accuracy.md, ``make accuracy``)."""
    return sorted(p for p in (ROOT / "docs").glob("*.md") if p.name != "accuracy.md")


def test_reference_docs_are_short_and_have_no_issue_numbers():
    import re

    pages = reference_pages()
    assert {"trackers.md", "contact-tracker.md", "orientation-filter.md", "blender.md",
            "protocol.md", "error-budget.md"} <= {p.name for p in pages}
    for page in pages:
        text = page.read_text(encoding="utf-8")
        assert len(text.splitlines()) <= 300, f"{page.name}: {len(text.splitlines())} lines"
        assert not re.search(r"\bissues? #?[0-9]+", text, re.I), page.name


def test_reference_docs_links_resolve():
    """Relative Markdown links and backticked `docs/….md` names on the
    reference pages (and the README) point at files that exist."""
    import re

    for page in [ROOT / "README.md", *reference_pages()]:
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#:]+\.md)(?:#[^)]*)?\)", text):
            assert (page.parent / target).is_file(), f"{page.name}: {target}"
        for target in re.findall(r"`(docs/[\w/.-]+\.md)`", text):
            assert (ROOT / target).is_file(), f"{page.name}: {target}"


@pytest.mark.parametrize("name, doc", [("render_tracker_params", "contact-tracker.md"),
                                       ("render_filter_params", "orientation-filter.md")])
def test_a_stale_parameter_table_fails_the_check_and_is_rewritten(name, doc, tmp_path, monkeypatch, capsys):
    tool = _tool(name)
    good = (ROOT / "docs" / doc).read_text(encoding="utf-8")
    row = next(ln for ln in tool.render().splitlines() if ln.startswith("| `"))
    assert row in good
    stale = tmp_path / doc
    stale.write_text(good.replace(row, row.replace("` | ", "` | 9", 1)), encoding="utf-8")
    monkeypatch.setattr(tool, "DOC", stale)
    assert tool.main(["--check"]) == 1
    assert "out of date" in capsys.readouterr().err
    assert stale.read_text(encoding="utf-8") != good         # --check leaves the doc alone
    assert tool.main([]) == 0
    assert stale.read_text(encoding="utf-8") == good         # the rewrite restores the table
    assert tool.main(["--check"]) == 0


def test_splice_replaces_only_the_marked_block():
    sys.path.insert(0, str(ROOT / "tools"))
    from param_tables import splice

    text = "head\n<!-- B -->\nold\n<!-- E -->\ntail <!-- B -->\n"
    assert splice(text, "<!-- B -->", "<!-- E -->", "<!-- B -->new<!-- E -->") == \
        "head\n<!-- B -->new<!-- E -->\ntail <!-- B -->\n"
    with pytest.raises(ValueError, match="x.md: marker not found: <!-- E -->"):
        splice("<!-- E --> <!-- B -->", "<!-- B -->", "<!-- E -->", "", "x.md")


def test_filter_parameter_table_is_up_to_date():
    tool = _tool("render_filter_params")
    text = (ROOT / "docs" / "orientation-filter.md").read_text(encoding="utf-8")
    assert tool.updated(text) == text, "run: .venv/bin/python tools/render_filter_params.py"
    assert tool.main(["--check"]) == 0


def test_every_filter_parameter_is_documented_once_with_unit_and_meaning(monkeypatch):
    import core.orientation_filter as of

    tool = _tool("render_filter_params")
    docs = tool.parameter_docs()
    # the docstring documents exactly the parameters the filter accepts
    assert set(docs) == set(of.DEFAULTS) | {"rate"}
    table = tool.render()
    for name in of.DEFAULTS:
        unit, meaning = docs[name]
        assert unit and meaning, name
        assert table.count(f"| `{name}` |") == 1, name
    assert "| `mag_min_undisturbed` | s | `0.25` |" in table
    assert "| `mag_dip_tol` | rad | `0.174533` (10 °) |" in table
    # a changed default shows in the rendered table: it is read from the code
    monkeypatch.setitem(of.DEFAULTS, "mag_min_undisturbed", 0.5)
    assert "| `mag_min_undisturbed` | s | `0.5` |" in tool.render()


def test_orientation_filter_docs_links_resolve():
    """The reference page and the experiment logs split from it link to
    each other (relative Markdown links to files that exist)."""
    import re

    pages = [ROOT / "docs" / "orientation-filter.md", ROOT / "docs" / "experiments" / "README.md",
             *sorted((ROOT / "docs" / "experiments").glob("orientation-filter-*.md"))]
    assert len(pages) >= 4
    index = pages[1].read_text(encoding="utf-8")
    for page in pages:
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#:]+\.md)(?:#[^)]*)?\)", text):
            assert (page.parent / target).is_file(), f"{page.name}: {target}"
        if page.name.startswith("orientation-filter-"):
            assert f"]({page.name})" in index, f"{page.name} not in docs/experiments/README.md"


def test_architecture_names_every_module():
    """docs/architecture.md names every module's room: each core/<name>.py
    and core/<package>/ by path, each module inside a package and each
    orient_addon module by name (in backticks); its picture exists."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = []
    for f in sorted((ROOT / "core").glob("*.py")):
        if f.name != "__init__.py" and f"`core/{f.name}`" not in text:
            missing.append(f"core/{f.name}")
    for pkg in sorted(p for p in (ROOT / "core").iterdir() if (p / "__init__.py").exists()):
        if f"`core/{pkg.name}/`" not in text:
            missing.append(f"core/{pkg.name}/")
        missing += [f"core/{pkg.name}/{f.name}" for f in sorted(pkg.glob("*.py"))
                    if f.name != "__init__.py" and f"`{f.stem}`" not in text]
    missing += [f"orient_addon/{f.name}" for f in sorted((ROOT / "orient_addon").glob("*.py"))
                if f.name != "__init__.py" and f"`{f.stem}`" not in text]
    missing += [f.name for f in sorted(ROOT.glob("*.py")) if f.name != "__init__.py" and f"`{f.name}`" not in text]
    assert not missing, f"not named in docs/architecture.md: {missing}"
    assert (ROOT / "docs" / "architecture.svg").stat().st_size > 1000

"""Generated blocks in the reference docs: splicing and the ``--check`` mode.

A generated block is the text between a ``BEGIN`` and an ``END`` marker line
(HTML comments, invisible in the rendered page), both kept.  The parameter
renderers (``tools/render_tracker_params.py`` for ``docs/contact-tracker.md``,
``tools/render_filter_params.py`` for ``docs/orientation-filter.md``) each
supply the markers and a ``render()`` that returns the block, markers
included; this module rewrites the doc or checks that it is up to date.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable


def splice(text: str, begin: str, end: str, block: str, doc: str = "the doc") -> str:
    """``text`` with everything from ``begin`` to ``end`` (markers included)
    replaced by ``block``.  A missing or misordered marker is a ``ValueError``
    naming ``doc`` and the marker."""
    a = text.find(begin)
    b = text.find(end, a + len(begin)) if a >= 0 else -1
    if a < 0 or b < 0:
        missing = begin if a < 0 else end
        raise ValueError(f"{doc}: marker not found: {missing}")
    return text[:a] + block + text[b + len(end):]


def main(argv, *, doc: Path, root: Path, begin: str, end: str, render: Callable[[], str],
         tool: str, description: str) -> int:
    """The renderers' command line: rewrite ``doc``'s generated block, or with
    ``--check`` leave it alone and return 1 (with one line on stderr naming
    ``tool``) when it differs from ``render()``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--check", action="store_true", help="exit 1 when the doc is out of date")
    args = ap.parse_args(argv)
    name = doc.relative_to(root) if doc.is_relative_to(root) else doc
    text = doc.read_text(encoding="utf-8")
    new = splice(text, begin, end, render(), str(name))
    if args.check:
        if new != text:
            print(f"{name} is out of date: run {tool}", file=sys.stderr)
            return 1
        return 0
    if new != text:
        doc.write_text(new, encoding="utf-8")
    return 0

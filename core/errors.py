"""The one error type for a user's bad input.

Every reader (mocap files, takes, packets, command-line options) raises
:class:`OrientInputError` for malformed input, naming the file, the position
in it and what was expected.  The command line and the Blender operators
catch exactly this type and show its one-line message; anything else is a
bug and may show a traceback.
"""

from __future__ import annotations

import os


class OrientInputError(ValueError):
    """Malformed or unsupported user input.

    Parameters
    ----------
    path:
        The file (or option / stream name) that is wrong.
    position:
        Where in it, in words: ``"line 12"``, ``"frame 40"``, ``"byte 1032"``,
        ``"option --noise"``; ``None`` when the whole input is concerned.
    expected:
        What was expected there, e.g. ``"6 numbers for the root channels"``.
    found:
        Optionally, what was found instead.
    """

    def __init__(self, path, position, expected, found=None):
        self.path = os.fspath(path) if path is not None else "<input>"
        self.position = position
        self.expected = expected
        self.found = found
        where = self.path if position is None else f"{self.path}: {position}"
        msg = f"{where}: expected {expected}"
        if found is not None:
            text = str(found)
            if len(text) > 60:
                text = text[:57] + "..."
            msg += f", found {text!r}"
        super().__init__(msg)

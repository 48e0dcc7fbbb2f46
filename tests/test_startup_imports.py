"""What Blender imports when it enables the extension stays light.

Blender imports the add-on's modules at every start once the extension is
enabled; scipy costs ~0.15 s of that on this machine (measured with
``python -X importtime``), so the modules the add-on imports at register
time must not pull it in.  Checked in a fresh interpreter (this process
has long imported scipy)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_core_modules_the_addon_registers_with_do_not_import_scipy():
    """Also what a conversion worker imports before its first take (the
    trackers: the CTKF needs scipy's erfc only when it runs)."""
    code = ("import sys; import core.quat, core.body, core.take, core.errors, core.takefile, core.trackers; "
            "q = core.quat.from_axis_angle([0, 0, 1], 0.5); core.body.BodyModel.builtin().fk(q[None, None].repeat(15, 1)); "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'); "
            "print(bad[:5]); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"scipy imported at add-on start: {r.stdout.strip()} {r.stderr.strip()[-300:]}"


def test_rotation_helpers_still_work_when_scipy_is_needed():
    """The lazily imported scipy path (matrix → quaternion) against an analytic rotation."""
    import numpy as np

    from core import quat as Q

    c, s = np.cos(0.3), np.sin(0.3)
    m = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])           # 0.3 rad about Z
    q = Q.from_matrix(m)
    assert np.allclose(q, [np.cos(0.15), 0, 0, np.sin(0.15)], atol=1e-12)

"""Orient core: bpy-free inertial motion capture (numpy + scipy only).

World frame everywhere: Z-up, right-handed, metres, seconds.
Quaternions are (w, x, y, z), scalar first, and rotate segment/sensor-local
vectors into the world frame.

Every import inside this package is relative, so that the package works both
as the top-level ``core`` (tests, command line) and as ``orient_mocap.core``
inside the Blender extension.
"""

__version__ = "0.1.0"

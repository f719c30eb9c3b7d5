"""The safety layer's stop-zone test as one compiled loop (numba, ``cache=True``).

:meth:`robotnav.control.safety.SafetyLayer.obstacle_in_stop_zone` asks whether a valid beam of
the raw scan ends inside the stop zone, ahead of the motion and within the footprint's lateral
extent. In numpy that is a dozen array operations on every beam of each new scan (the valid
mask, the endpoints in the laser frame and in base_link, their distances: ~60 us on the
development machine, every other cycle) and a few more on every cycle. :func:`hit` walks the
beams once with the same operations in the same order (no fastmath, libm's ``hypot`` as numpy's,
skipped where a coordinate alone puts the beam outside the zone) and stops at the first beam that
stops the robot: the same answer, in a few microseconds.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def hit(ranges, cos_a, sin_a, range_min, range_max, mount_x, mount_y, mount_c, mount_s, ux, uy, zone,
        half_width):
    """Whether a beam with a finite range in [``range_min``, ``range_max``] ends, in base_link
    (the laser mounted at (``mount_x``, ``mount_y``), yaw with cosine ``mount_c`` and sine
    ``mount_s``), closer than ``zone`` to the robot's centre, ahead along the unit motion
    direction (``ux``, ``uy``) and less than ``half_width`` to either side of it."""
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if not (math.isfinite(r) and r >= range_min and r <= range_max):
            continue
        lx = r * cos_a[i]
        ly = r * sin_a[i]
        px = mount_x + mount_c * lx - mount_s * ly
        py = mount_y + mount_s * lx + mount_c * ly
        # hypot(px, py) >= max(|px|, |py|) (libm's hypot is faithfully rounded): most beams end
        # outside the zone's square, and hypot is the dear part of the loop
        if abs(px) >= zone or abs(py) >= zone or not math.hypot(px, py) < zone:
            continue
        along = px * ux + py * uy
        lateral = abs(-px * uy + py * ux)
        if along > 0 and lateral < half_width:
            return True
    return False


def warm_up() -> None:
    """Compile (or load from the cache) before the first control cycle needs it (a scan's
    ranges are read-only)."""
    ranges = np.array([1.0, np.inf])
    trig = np.ones(2)
    for writable in (False, True):
        ranges.setflags(write=writable)
        hit(ranges, trig, trig, 0.1, 10.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.3, 0.2)

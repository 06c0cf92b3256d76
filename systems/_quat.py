"""Inlined numba helpers on xyzw quaternions shared by the kernels (no state, no allocation)."""

from __future__ import annotations

import math

from numba import njit

JIT = dict(cache=True, nogil=True, fastmath=True)
"""Options for every per-frame kernel; parallel kernels add ``parallel=True``."""

# Below this dot product slerp falls back to normalised lerp (three.js uses the same threshold).
NLERP_ABOVE = 0.9995


@njit(inline="always", **JIT)
def slerp_into(out, a, b, s):
    """``out[:4] = slerp(a, b, s)`` along the shorter arc; a, b are unit xyzw quaternions."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    d = ax * bx + ay * by + az * bz + aw * bw
    if d < 0.0:
        bx, by, bz, bw, d = -bx, -by, -bz, -bw, -d
    if d > NLERP_ABOVE:
        wa = 1.0 - s
        wb = s
    else:
        theta = math.acos(min(d, 1.0))
        inv = 1.0 / math.sin(theta)
        wa = math.sin((1.0 - s) * theta) * inv
        wb = math.sin(s * theta) * inv
    x = wa * ax + wb * bx
    y = wa * ay + wb * by
    z = wa * az + wb * bz
    w = wa * aw + wb * bw
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n > 0.0:
        x, y, z, w = x / n, y / n, z / n, w / n
    else:
        x, y, z, w = 0.0, 0.0, 0.0, 1.0
    out[0] = x
    out[1] = y
    out[2] = z
    out[3] = w

"""Inlined numba helpers on xyzw quaternions shared by the kernels (no state, no allocation)."""

from __future__ import annotations

import math

from numba import njit

JIT = dict(cache=True, nogil=True, fastmath=True)
"""Options for every per-frame kernel; parallel kernels add ``parallel=True``."""

# At or above this dot product (keys at most 90 degrees apart as rotations, 45 as quaternions)
# the slerp weights sin(s theta) / sin(theta) come from a polynomial in cos(theta) instead of
# acos and sin: the series of D. Eberly, "A Fast and Accurate Algorithm for Computing SLERP"
# (2011), whose eight terms are within 3.3e-9 of the trigonometric weights on that range (and
# exact, not nlerp, for nearly equal keys). Keyframes are nearly always this close; below it
# the weights use acos and sin.
SERIES_ABOVE = 0.7071


@njit(inline="always", **JIT)
def _sin_ratio(s, xm1):
    """``sin(s theta) / sin(theta)`` for ``xm1 = cos(theta) - 1`` (Horner form of the series:
    term i multiplies by ``(s^2 - i^2) (x - 1) / (i (2 i + 1))``)."""
    s2 = s * s
    acc = 1.0 + (s2 - 64.0) * xm1 * (1.0 / 136.0)
    acc = 1.0 + (s2 - 49.0) * xm1 * (1.0 / 105.0) * acc
    acc = 1.0 + (s2 - 36.0) * xm1 * (1.0 / 78.0) * acc
    acc = 1.0 + (s2 - 25.0) * xm1 * (1.0 / 55.0) * acc
    acc = 1.0 + (s2 - 16.0) * xm1 * (1.0 / 36.0) * acc
    acc = 1.0 + (s2 - 9.0) * xm1 * (1.0 / 21.0) * acc
    acc = 1.0 + (s2 - 4.0) * xm1 * (1.0 / 10.0) * acc
    acc = 1.0 + (s2 - 1.0) * xm1 * (1.0 / 3.0) * acc
    return s * acc


@njit(inline="always", **JIT)
def slerp_into(out, a, b, s):
    """``out[:4] = slerp(a, b, s)`` along the shorter arc; a, b are unit xyzw quaternions."""
    x, y, z, w = slerp(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3], s)
    out[0] = x
    out[1] = y
    out[2] = z
    out[3] = w


@njit(inline="always", **JIT)
def slerp(ax, ay, az, aw, bx, by, bz, bw, s):
    """``slerp(a, b, s)`` along the shorter arc as an xyzw tuple, for unit xyzw quaternions given
    by their components (no array views: a kernel's innermost loop indexes its arrays in place)."""
    d = ax * bx + ay * by + az * bz + aw * bw
    if d < 0.0:
        bx, by, bz, bw, d = -bx, -by, -bz, -bw, -d
    if d >= SERIES_ABOVE:
        xm1 = min(d, 1.0) - 1.0
        wa = _sin_ratio(1.0 - s, xm1)
        wb = _sin_ratio(s, xm1)
    else:
        theta = math.acos(d)
        inv = 1.0 / math.sin(theta)
        wa = math.sin((1.0 - s) * theta) * inv
        wb = math.sin(s * theta) * inv
    x = wa * ax + wb * bx
    y = wa * ay + wb * by
    z = wa * az + wb * bz
    w = wa * aw + wb * bw
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n > 0.0:
        return x / n, y / n, z / n, w / n
    return 0.0, 0.0, 0.0, 1.0

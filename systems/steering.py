"""Agents' goals and motion: preferred velocities from goals (before avoidance), then the move
(after it), kept off obstacles, with headings turned toward the velocity at a bounded rate.

Goals live in a bank of the agents table (:mod:`oslecs.agents`): goal ``g`` has a ``kind``, its
points ``points[start[g] : start[g] + count[g]]`` and parameters ``param[g] = (reach, lookahead,
flag, seed)``. Each agent holds its goal, a ``cursor`` (which waypoint, path segment, exit or
wander target it is at), ``arrived``, a lateral offset on paths and its current ``target``.

- ``WAYPOINTS``: the points in order (one point: a point goal); ``flag`` 1 loops.
- ``PATH``: a polyline followed with a look-ahead, each agent ``lateral`` metres to its left.
- ``WANDER``: random targets (seeded, one stream per agent) in the box of the two points.
- ``EACH``: one point per agent, the agent's ``cursor`` (set once) picks it.
- ``EXITS``: the nearest of the first ``count`` points, then (``flag`` 1) the point after that
  exit in the second half of the points.
"""

from __future__ import annotations

import math

from numba import njit, prange

from ._quat import JIT
from .avoidance import _closest

WAYPOINTS, PATH, WANDER, EXITS, EACH = 1, 2, 3, 4, 5
#: An agent heading for its last target slows so as to take at least this long to get there (s).
ARRIVAL_TIME = 1.0


@njit(inline="always", **JIT)
def _unit_random(seed, key, counter, lane):
    """A uniform number in [0, 1) from (seed, key, counter, lane): splitmix64 of their mix."""
    z = (seed * 0x9E3779B97F4A7C15 + key * 0xBF58476D1CE4E5B9 + counter * 0x94D049BB133111EB + lane) \
        & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z = z ^ (z >> 31)
    return (z >> 11) * (1.0 / 9007199254740992.0)


@njit(**JIT)
def _path_target(i, px, pz, start, count, lookahead, lateral, points, cursor, target):
    """Aim point on a path (into ``target[i]``) and the path length left; advances ``cursor[i]``."""
    s0 = cursor[i]
    best, best_d, best_t = s0, math.inf, 0.0
    for s in range(s0, min(s0 + 3, count - 1)):
        ax, az = points[start + s, 0], points[start + s, 1]
        ex, ez = points[start + s + 1, 0] - ax, points[start + s + 1, 1] - az
        ll = ex * ex + ez * ez
        t = min(max(((px - ax) * ex + (pz - az) * ez) / ll, 0.0), 1.0) if ll > 0.0 else 0.0
        dx, dz = ax + t * ex - px, az + t * ez - pz
        d = dx * dx + dz * dz
        if d < best_d - 1e-12:
            best, best_d, best_t = s, d, t
    cursor[i] = best
    # walk ``lookahead`` metres on from the projection; the rest of the path's length on the way
    s, t, ahead = best, best_t, lookahead
    left = 0.0
    tx = tz = nx = nz = 0.0
    found = False
    while s < count - 1:
        ax, az = points[start + s, 0], points[start + s, 1]
        ex, ez = points[start + s + 1, 0] - ax, points[start + s + 1, 1] - az
        seg = math.sqrt(ex * ex + ez * ez)
        rest = seg * (1.0 - t)
        if seg > 0.0 and not found:  # the lane's side: the aim's segment, or the last one past the end
            nx, nz = -ez / seg, ex / seg  # left of the direction of travel (x, z): (-ez, ex)
        if not found and rest >= ahead and seg > 0.0:
            u = t + ahead / seg
            tx, tz = ax + u * ex, az + u * ez
            found = True
        elif not found:
            ahead -= rest
        left += rest
        s += 1
        t = 0.0
    if not found:
        tx, tz = points[start + count - 1, 0], points[start + count - 1, 1]
    target[i, 0] = tx + lateral * nx
    target[i, 1] = tz + lateral * nz
    return left


@njit(inline="always", **JIT)
def _steer_one(i, position, velocity, speed, max_accel, goal, cursor, arrived, lateral, key, target,
               kind, start, count, param, points, dt, preferred):
    px, pz = position[i, 0], position[i, 1]
    g = goal[i]
    wx = wz = 0.0
    if g >= 0 and arrived[i] == 0:
        k = kind[g]
        reach = param[g, 0]
        final = True
        left = -1.0
        if k == EACH:
            c = start[g] + cursor[i]
            target[i, 0] = points[c, 0]
            target[i, 1] = points[c, 1]
            if (points[c, 0] - px) ** 2 + (points[c, 1] - pz) ** 2 <= reach * reach:
                arrived[i] = 1
        elif k == WAYPOINTS:
            c = cursor[i]
            n = count[g]
            tx, tz = points[start[g] + c, 0], points[start[g] + c, 1]
            if (tx - px) ** 2 + (tz - pz) ** 2 <= reach * reach:
                if c + 1 < n:
                    c += 1
                elif param[g, 2] > 0.5 and n > 1:
                    c = 0
                else:
                    arrived[i] = 1
                cursor[i] = c
                tx, tz = points[start[g] + c, 0], points[start[g] + c, 1]
            final = c == n - 1 and param[g, 2] <= 0.5
            target[i, 0] = tx
            target[i, 1] = tz
        elif k == PATH:
            left = _path_target(i, px, pz, start[g], count[g], param[g, 1], lateral[i], points, cursor, target)
            ex = points[start[g] + count[g] - 1, 0] - px
            ez = points[start[g] + count[g] - 1, 1] - pz
            if cursor[i] == count[g] - 2 and left <= reach and ex * ex + ez * ez <= (reach + abs(lateral[i])) ** 2:
                arrived[i] = 1
            final = left <= param[g, 1]
        elif k == WANDER:
            tx, tz = target[i, 0], target[i, 1]
            if cursor[i] == 0 or (tx - px) ** 2 + (tz - pz) ** 2 <= reach * reach:
                c = cursor[i] + 1
                seed = int(param[g, 3])
                ax, az = points[start[g], 0], points[start[g], 1]
                bx, bz = points[start[g] + 1, 0], points[start[g] + 1, 1]
                target[i, 0] = ax + (bx - ax) * _unit_random(seed, key[i], c, 0)
                target[i, 1] = az + (bz - az) * _unit_random(seed, key[i], c, 1)
                cursor[i] = c
            final = False
        else:  # EXITS
            n = count[g]
            c = cursor[i]
            if c == 0:
                best, best_d = 0, math.inf
                for e in range(n):
                    d = (points[start[g] + e, 0] - px) ** 2 + (points[start[g] + e, 1] - pz) ** 2
                    if d < best_d:
                        best, best_d = e, d
                target[i, 0] = points[start[g] + best, 0]
                target[i, 1] = points[start[g] + best, 1]
                if best_d <= reach * reach:
                    if param[g, 2] > 0.5:
                        cursor[i] = 1 + best
                    else:
                        arrived[i] = 1
                final = param[g, 2] <= 0.5
            if cursor[i] > 0:
                e = cursor[i] - 1
                target[i, 0] = points[start[g] + n + e, 0]
                target[i, 1] = points[start[g] + n + e, 1]
                if (target[i, 0] - px) ** 2 + (target[i, 1] - pz) ** 2 <= reach * reach:
                    arrived[i] = 1
        if arrived[i] == 0:
            dx, dz = target[i, 0] - px, target[i, 1] - pz
            d = math.sqrt(dx * dx + dz * dz)
            if d > 1e-9:
                v = speed[i]
                if final:
                    v = min(v, (left if left >= 0.0 else d) / ARRIVAL_TIME)
                wx, wz = dx / d * v, dz / d * v
    # at most max_accel away from the current velocity (starts and stops without a jolt)
    ax, az = wx - velocity[i, 0], wz - velocity[i, 1]
    a = math.sqrt(ax * ax + az * az)
    lim = max_accel[i] * dt
    if a > lim and a > 0.0:
        ax, az = ax * (lim / a), az * (lim / a)
    preferred[i, 0] = velocity[i, 0] + ax
    preferred[i, 1] = velocity[i, 1] + az


@njit(parallel=True, **JIT)
def steer(position, velocity, speed, max_accel, goal, cursor, arrived, lateral, key, target,
          kind, start, count, param, points, dt, preferred):
    """``preferred (n, 2)``: each agent's velocity toward its goal at its preferred speed (slowing
    before its last target), changed by at most ``max_accel * dt`` from its velocity; goals'
    cursors advance and ``arrived`` is set as agents reach them."""
    for i in prange(position.shape[0]):
        _steer_one(i, position, velocity, speed, max_accel, goal, cursor, arrived, lateral, key, target,
                   kind, start, count, param, points, dt, preferred)


@njit(inline="always", **JIT)
def _crosses(p0x, p0z, p1x, p1z, seg, s):
    """Whether the step p0 -> p1 comes within the radius of obstacle piece ``s`` (or, for a piece of
    radius 0, crosses it)."""
    ax, az, bx, bz, r = seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3], seg[s, 4]
    d1 = (bx - ax) * (p0z - az) - (bz - az) * (p0x - ax)
    d2 = (bx - ax) * (p1z - az) - (bz - az) * (p1x - ax)
    d3 = (p1x - p0x) * (az - p0z) - (p1z - p0z) * (ax - p0x)
    d4 = (p1x - p0x) * (bz - p0z) - (p1z - p0z) * (bx - p0x)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    if r <= 0.0:
        return False
    # a round piece: the closest approach of the two segments (end points against the other segment)
    _, _, _, g = _closest(p0x, p0z, seg, s)
    if g < 0.0:
        return False  # it started inside (pushed out below): no crossing to refuse
    _, _, _, g1 = _closest(p1x, p1z, seg, s)
    if g1 < 0.0:
        return True
    return False


@njit(inline="always", **JIT)
def _move_one(i, position, velocity, new_velocity, radius, heading, turn_rate, seg, og_start, og_items,
              ox0, oz0, ocell, onx, onz, dt):
    p0x, p0z = position[i, 0], position[i, 1]
    vx, vz = new_velocity[i, 0], new_velocity[i, 1]
    p1x, p1z = p0x + vx * dt, p0z + vz * dt
    if og_items.shape[0] > 0:
        cx = int(math.floor((p0x - ox0) / ocell))
        cz = int(math.floor((p0z - oz0) / ocell))
        if 0 <= cx < onx and 0 <= cz < onz:
            c = cz * onx + cx
            r = radius[i]
            for q in range(og_start[c], og_start[c + 1]):  # push the end of the step off every piece
                s = og_items[q]
                qx, qz, d, gap = _closest(p1x, p1z, seg, s)
                if gap < r and d > 1e-9:
                    k = (seg[s, 4] + r) / d
                    p1x, p1z = qx + (p1x - qx) * k, qz + (p1z - qz) * k
            for q in range(og_start[c], og_start[c + 1]):  # and refuse a step through one
                if _crosses(p0x, p0z, p1x, p1z, seg, og_items[q]):
                    p1x, p1z = p0x, p0z
                    break
    velocity[i, 0] = (p1x - p0x) / dt
    velocity[i, 1] = (p1z - p0z) / dt
    position[i, 0] = p1x
    position[i, 1] = p1z
    sp = math.sqrt(vx * vx + vz * vz)
    if sp > 0.05:  # turn toward the velocity (heading 0 faces +z, pi/2 faces +x)
        want = math.atan2(vx, vz)
        h = heading[i]
        diff = want - h
        diff -= 2.0 * math.pi * math.floor((diff + math.pi) / (2.0 * math.pi))
        step = turn_rate[i] * dt
        if diff > step:
            diff = step
        elif diff < -step:
            diff = -step
        h += diff
        h -= 2.0 * math.pi * math.floor((h + math.pi) / (2.0 * math.pi))
        heading[i] = h


@njit(parallel=True, **JIT)
def move(position, velocity, new_velocity, radius, heading, turn_rate, seg, og_start, og_items,
         ox0, oz0, ocell, onx, onz, dt):
    """Each agent moves by ``new_velocity * dt``, pushed off obstacle pieces it would end within its
    radius of and kept where it was when the step would cross one; ``velocity`` := the move / dt;
    headings turn toward the velocity by at most ``turn_rate * dt``."""
    for i in prange(position.shape[0]):
        _move_one(i, position, velocity, new_velocity, radius, heading, turn_rate, seg, og_start, og_items,
                  ox0, oz0, ocell, onx, onz, dt)

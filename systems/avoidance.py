"""Local avoidance: agents binned in a uniform grid, then ORCA (optimal reciprocal collision
avoidance, van den Berg et al. 2011, the method of RVO2) for every agent at once.

One step, over the agents table (:mod:`oslecs.agents`; A agents, positions on the ground plane
as ``(x, z)``):

1. :func:`_bin` sorts the agents by grid cell (a counting sort; cell side at least the neighbour
   distance) and copies their positions, velocities and radii into that order, so the agents one
   chunk of the parallel loop works on, and their neighbours, are near each other in memory.
2. :func:`_orca` finds each agent's ``max_neighbours`` nearest agents within
   ``neighbour_distance`` (the 3 x 3 cells around it; ties by index) and the static obstacle
   pieces within reach (a precomputed grid of them), turns each into a half-plane of permitted
   velocities, and solves RVO2's linear programs for the permitted velocity closest to the
   preferred one. Obstacle half-planes are hard; when the agents' ones cannot all be met, the
   one violated least is chosen (RVO2's third program).

Every agent's result depends only on the state before the step (read from the sorted copies)
and on its own neighbours, in a fixed order: the result is the same for any number of threads
and any chunking.

Obstacles are line segments with a radius (a polygon's edges have radius 0; a circle is a segment
of length 0 with its radius). Each piece is convex, so the half-plane through its closest point
to an agent separates the two: "move toward it at most ``(distance - radius) / obstacle_horizon``"
keeps the agent off it for that long, and off for good when applied every step (a conservative
form of RVO2's obstacle cones; see docs/agents.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_num_threads, njit, prange

from ._quat import JIT

#: Most obstacle pieces one agent takes into account (the nearest first).
MAX_OBSTACLE_LINES = 16
#: Each of the parallel loop's threads gets about this many chunks of agents (load balance).
CHUNKS_PER_THREAD = 8
_EPS = 1e-9


# -- the grid -----------------------------------------------------------------------------------

@njit(**JIT)
def _bounds(pos):
    x0 = z0 = math.inf
    x1 = z1 = -math.inf
    for i in range(pos.shape[0]):
        x, z = pos[i, 0], pos[i, 1]
        x0 = min(x0, x)
        x1 = max(x1, x)
        z0 = min(z0, z)
        z1 = max(z1, z)
    return x0, z0, x1, z1


@njit(**JIT)
def _bin(pos, vel, radius, x0, z0, cell, nx, nz, cell_of, cell_start, order, spos, svel, srad):
    """Counting sort of the agents by cell: ``order[k]`` is the agent at sorted place k, the agents
    of cell c are places ``cell_start[c] .. cell_start[c + 1] - 1`` (in index order), and the sorted
    copies ``spos, svel, srad`` follow ``order``."""
    n = pos.shape[0]
    cells = nx * nz
    for c in range(cells + 1):
        cell_start[c] = 0
    inv = 1.0 / cell
    for i in range(n):
        cx = min(max(int((pos[i, 0] - x0) * inv), 0), nx - 1)
        cz = min(max(int((pos[i, 1] - z0) * inv), 0), nz - 1)
        c = cz * nx + cx
        cell_of[i] = c
        cell_start[c + 1] += 1
    for c in range(cells):
        cell_start[c + 1] += cell_start[c]
    # place agents (cell_start[c] is used as a cursor, then restored)
    for i in range(n):
        c = cell_of[i]
        k = cell_start[c]
        order[k] = i
        cell_start[c] = k + 1
    for c in range(cells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0
    for k in range(n):
        i = order[k]
        spos[k, 0] = pos[i, 0]
        spos[k, 1] = pos[i, 1]
        svel[k, 0] = vel[i, 0]
        svel[k, 1] = vel[i, 1]
        srad[k] = radius[i]


def grid_shape(bounds, cell: float, max_cells: int):
    """``(x0, z0, cell, nx, nz)`` of a grid over ``bounds`` with cells of at least ``cell`` and at
    most ``max_cells`` cells (cells grow when agents spread far)."""
    x0, z0, x1, z1 = bounds
    w, d = max(x1 - x0, 0.0), max(z1 - z0, 0.0)
    cell = max(float(cell), 1e-6)
    while (int(w / cell) + 1) * (int(d / cell) + 1) > max_cells:
        cell *= 1.5
    return x0, z0, cell, int(w / cell) + 1, int(d / cell) + 1


# -- ORCA lines and linear programs (RVO2's Agent.cpp, with lines as rows px, py, dx, dy) --------

@njit(inline="always", **JIT)
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(**JIT)
def _lp1(lines, no, radius, ox, oy, direction_opt, result):
    px, py, dx, dy = lines[no, 0], lines[no, 1], lines[no, 2], lines[no, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False  # the speed circle misses this line
    s = math.sqrt(disc)
    t_left = -dot - s
    t_right = -dot + s
    for i in range(no):
        den = _det(dx, dy, lines[i, 2], lines[i, 3])
        num = _det(lines[i, 2], lines[i, 3], px - lines[i, 0], py - lines[i, 1])
        if abs(den) <= _EPS:
            if num < 0.0:
                return False  # parallel and on the wrong side
            continue
        t = num / den
        if den >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if direction_opt:
        t = t_right if ox * dx + oy * dy > 0.0 else t_left
    else:
        t = dx * (ox - px) + dy * (oy - py)
        t = min(max(t, t_left), t_right)
    result[0] = px + t * dx
    result[1] = py + t * dy
    return True


@njit(**JIT)
def _lp2(lines, n, radius, ox, oy, direction_opt, result):
    """Permitted velocity closest to ``(ox, oy)`` (or furthest along it: ``direction_opt``) within
    ``radius``; returns the number of lines met (``n`` when all are), ``result`` the velocity."""
    if direction_opt:
        result[0] = ox * radius
        result[1] = oy * radius
    elif ox * ox + oy * oy > radius * radius:
        s = radius / math.sqrt(ox * ox + oy * oy)
        result[0] = ox * s
        result[1] = oy * s
    else:
        result[0] = ox
        result[1] = oy
    for i in range(n):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1]) > 0.0:
            rx, ry = result[0], result[1]
            if not _lp1(lines, i, radius, ox, oy, direction_opt, result):
                result[0] = rx
                result[1] = ry
                return i
    return n


@njit(**JIT)
def _lp3(lines, n, n_obstacle, begin, radius, result, proj, tmp):
    """When the lines from ``begin`` on cannot all be met: the velocity that violates the worst of
    them least, keeping the first ``n_obstacle`` (obstacle) lines."""
    distance = 0.0
    for i in range(begin, n):
        ix, iy, idx, idy = lines[i, 0], lines[i, 1], lines[i, 2], lines[i, 3]
        if _det(idx, idy, ix - result[0], iy - result[1]) > distance:
            m = 0
            for j in range(n_obstacle):
                for k in range(4):
                    proj[m, k] = lines[j, k]
                m += 1
            for j in range(n_obstacle, i):
                jx, jy, jdx, jdy = lines[j, 0], lines[j, 1], lines[j, 2], lines[j, 3]
                det = _det(idx, idy, jdx, jdy)
                if abs(det) <= _EPS:
                    if idx * jdx + idy * jdy > 0.0:
                        continue  # same direction
                    px = 0.5 * (ix + jx)
                    py = 0.5 * (iy + jy)
                else:
                    s = _det(jdx, jdy, ix - jx, iy - jy) / det
                    px = ix + s * idx
                    py = iy + s * idy
                ddx = jdx - idx
                ddy = jdy - idy
                norm = math.sqrt(ddx * ddx + ddy * ddy)
                if norm <= _EPS:
                    continue
                proj[m, 0] = px
                proj[m, 1] = py
                proj[m, 2] = ddx / norm
                proj[m, 3] = ddy / norm
                m += 1
            tmp[0] = result[0]
            tmp[1] = result[1]
            if _lp2(proj, m, radius, -idy, idx, True, result) < m:
                result[0] = tmp[0]  # cannot happen in principle (rounding): keep the last result
                result[1] = tmp[1]
            distance = _det(idx, idy, ix - result[0], iy - result[1])


@njit(inline="always", **JIT)
def _closest(px, pz, seg, s):
    """Closest point of obstacle piece ``s`` to ``(px, pz)`` and the distance to its surface."""
    ax, az, bx, bz, r = seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3], seg[s, 4]
    ex, ez = bx - ax, bz - az
    ll = ex * ex + ez * ez
    t = 0.0
    if ll > 0.0:
        t = min(max(((px - ax) * ex + (pz - az) * ez) / ll, 0.0), 1.0)
    cx, cz = ax + t * ex, az + t * ez
    d = math.sqrt((cx - px) * (cx - px) + (cz - pz) * (cz - pz))
    return cx, cz, d, d - r


@njit(**JIT)
def _agent(k, spos, svel, srad, cell_start, x0, z0, cell, nx, nz, pref, max_speed,
           seg, og_start, og_items, ox0, oz0, ocell, onx, onz,
           neighbour_distance, max_neighbours, horizon, obstacle_horizon, dt,
           lines, proj, nbr, nbr_d, result, tmp):
    """The new velocity of the agent at sorted place ``k`` (into ``result``)."""
    px, pz = spos[k, 0], spos[k, 1]
    vx, vz = svel[k, 0], svel[k, 1]
    r = srad[k]
    n = 0
    # -- static obstacles: the nearest pieces within reach, as hard lines
    n_obstacle = 0
    if og_items.shape[0] > 0:
        cx = int(math.floor((px - ox0) / ocell))
        cz = int(math.floor((pz - oz0) / ocell))
        if 0 <= cx < onx and 0 <= cz < onz:
            c = cz * onx + cx
            inv_h = 1.0 / obstacle_horizon
            for q in range(og_start[c], og_start[c + 1]):
                s = og_items[q]
                qx, qz, d, gap = _closest(px, pz, seg, s)
                if d <= _EPS:
                    continue  # on the centre line of a piece: no direction to keep off
                ux, uz = (qx - px) / d, (qz - pz) / d  # toward the obstacle
                reach = gap - r
                bound = reach * inv_h if reach > 0.0 else reach / dt  # overlapping: move out this step
                if reach > max_speed[k] * obstacle_horizon:
                    continue  # too far to matter in the horizon
                # keep only the MAX_OBSTACLE_LINES nearest (insertion by reach, then piece index)
                m = n_obstacle
                if m == MAX_OBSTACLE_LINES:
                    if reach >= nbr_d[MAX_OBSTACLE_LINES - 1 + max_neighbours]:
                        continue
                    m -= 1
                while m > 0 and (nbr_d[m - 1 + max_neighbours] > reach):
                    for t in range(4):
                        lines[m, t] = lines[m - 1, t]
                    nbr_d[m + max_neighbours] = nbr_d[m - 1 + max_neighbours]
                    m -= 1
                # permitted: v . u <= bound; line point on the boundary, direction with the permitted
                # side on its right ((u, direction) turns the same way as RVO2's)
                lines[m, 0] = ux * bound
                lines[m, 1] = uz * bound
                lines[m, 2] = -uz
                lines[m, 3] = ux
                nbr_d[m + max_neighbours] = reach
                if n_obstacle < MAX_OBSTACLE_LINES:
                    n_obstacle += 1
    n = n_obstacle
    # -- neighbours: the max_neighbours nearest within neighbour_distance (ties by sorted place)
    count = 0
    rr = neighbour_distance * neighbour_distance
    gx = min(max(int((px - x0) / cell), 0), nx - 1)
    gz = min(max(int((pz - z0) / cell), 0), nz - 1)
    for cz in range(max(gz - 1, 0), min(gz + 2, nz)):
        for cx in range(max(gx - 1, 0), min(gx + 2, nx)):
            c = cz * nx + cx
            for j in range(cell_start[c], cell_start[c + 1]):
                if j == k:
                    continue
                ddx, ddz = spos[j, 0] - px, spos[j, 1] - pz
                d2 = ddx * ddx + ddz * ddz
                if d2 >= rr:
                    continue
                m = count
                if m == max_neighbours:
                    last = max_neighbours - 1
                    if d2 > nbr_d[last] or (d2 == nbr_d[last] and j > nbr[last]):
                        continue
                    m -= 1
                while m > 0 and (nbr_d[m - 1] > d2 or (nbr_d[m - 1] == d2 and nbr[m - 1] > j)):
                    nbr_d[m] = nbr_d[m - 1]
                    nbr[m] = nbr[m - 1]
                    m -= 1
                nbr_d[m] = d2
                nbr[m] = j
                if count < max_neighbours:
                    count += 1
    inv_h = 1.0 / horizon
    inv_dt = 1.0 / dt
    for q in range(count):
        j = nbr[q]
        rpx, rpz = spos[j, 0] - px, spos[j, 1] - pz
        rvx, rvz = vx - svel[j, 0], vz - svel[j, 1]
        dist_sq = rpx * rpx + rpz * rpz
        comb = r + srad[j]
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            wx, wz = rvx - inv_h * rpx, rvz - inv_h * rpz  # from the cut-off centre to the relative velocity
            w_sq = wx * wx + wz * wz
            dot1 = wx * rpx + wz * rpz
            if dot1 < 0.0 and dot1 * dot1 > comb_sq * w_sq:  # onto the cut-off circle
                wl = math.sqrt(w_sq)
                uwx, uwz = wx / wl, wz / wl
                ldx, ldz = uwz, -uwx
                s = comb * inv_h - wl
                ux, uz = s * uwx, s * uwz
            else:  # onto a leg
                leg = math.sqrt(dist_sq - comb_sq)
                if _det(rpx, rpz, wx, wz) > 0.0:
                    ldx = (rpx * leg - rpz * comb) / dist_sq
                    ldz = (rpx * comb + rpz * leg) / dist_sq
                else:
                    ldx = -(rpx * leg + rpz * comb) / dist_sq
                    ldz = -(-rpx * comb + rpz * leg) / dist_sq
                dot2 = rvx * ldx + rvz * ldz
                ux, uz = dot2 * ldx - rvx, dot2 * ldz - rvz
        else:  # overlapping: get apart within this step
            wx, wz = rvx - inv_dt * rpx, rvz - inv_dt * rpz
            wl = math.sqrt(wx * wx + wz * wz)
            if wl <= _EPS:  # same place, same velocity: part along the sorted order, deterministically
                wx, wz, wl = (1.0, 0.0, 1.0) if j > k else (-1.0, 0.0, 1.0)
            uwx, uwz = wx / wl, wz / wl
            ldx, ldz = uwz, -uwx
            s = comb * inv_dt - wl
            ux, uz = s * uwx, s * uwz
        lines[n, 0] = vx + 0.5 * ux
        lines[n, 1] = vz + 0.5 * uz
        lines[n, 2] = ldx
        lines[n, 3] = ldz
        n += 1
    fail = _lp2(lines, n, max_speed[k], pref[k, 0], pref[k, 1], False, result)
    if fail < n:
        _lp3(lines, n, n_obstacle, fail, max_speed[k], result, proj, tmp)


@njit(parallel=True, **JIT)
def _orca(order, spos, svel, srad, cell_start, x0, z0, cell, nx, nz, pref_sorted, max_sorted,
          seg, og_start, og_items, ox0, oz0, ocell, onx, onz,
          neighbour_distance, max_neighbours, horizon, obstacle_horizon, dt,
          lines, proj, nbr, nbr_d, result, new_velocity):
    n = order.shape[0]
    chunks = lines.shape[0]
    size = (n + chunks - 1) // chunks
    for c in prange(chunks):
        for k in range(c * size, min(n, (c + 1) * size)):
            _agent(k, spos, svel, srad, cell_start, x0, z0, cell, nx, nz, pref_sorted, max_sorted,
                   seg, og_start, og_items, ox0, oz0, ocell, onx, onz,
                   neighbour_distance, max_neighbours, horizon, obstacle_horizon, dt,
                   lines[c], proj[c], nbr[c], nbr_d[c], result[c], result[c, 2:])
            i = order[k]
            new_velocity[i, 0] = result[c, 0]
            new_velocity[i, 1] = result[c, 1]


@njit(**JIT)
def _gather(order, pref, max_speed, pref_sorted, max_sorted):
    for k in range(order.shape[0]):
        i = order[k]
        pref_sorted[k, 0] = pref[i, 0]
        pref_sorted[k, 1] = pref[i, 1]
        max_sorted[k] = max_speed[i]


# -- the obstacle grid (built when obstacles or the reach change, in numpy) ----------------------

def obstacle_grid(seg: np.ndarray, reach: float, cell: float):
    """``(start, items, x0, z0, cell, nx, nz)``: for each cell, the pieces within ``reach`` of some
    point of it (each piece's box grown by ``reach`` and a cell's diagonal, so nothing is missed)."""
    if len(seg) == 0:
        return np.zeros(2, np.int32), np.zeros(0, np.int32), 0.0, 0.0, 1.0, 1, 1
    lo = np.minimum(seg[:, :2], seg[:, 2:4]) - seg[:, 4:5] - reach
    hi = np.maximum(seg[:, :2], seg[:, 2:4]) + seg[:, 4:5] + reach
    x0, z0 = lo.min(axis=0)
    x1, z1 = hi.max(axis=0)
    cell = max(float(cell), 1e-3)
    while (int((x1 - x0) / cell) + 1) * (int((z1 - z0) / cell) + 1) > 1 << 20:
        cell *= 1.5
    nx, nz = int((x1 - x0) / cell) + 1, int((z1 - z0) / cell) + 1
    buckets = [[] for _ in range(nx * nz)]
    for s in range(len(seg)):
        ax0, az0 = ((lo[s] - (x0, z0)) / cell).astype(int)
        ax1, az1 = np.minimum(((hi[s] - (x0, z0)) / cell).astype(int), (nx - 1, nz - 1))
        for cz in range(az0, az1 + 1):
            for cx in range(ax0, ax1 + 1):
                buckets[cz * nx + cx].append(s)
    start = np.zeros(nx * nz + 1, np.int32)
    start[1:] = np.cumsum([len(b) for b in buckets])
    items = np.array([s for b in buckets for s in b], np.int32)
    return start, items, float(x0), float(z0), cell, nx, nz


class Avoidance:
    """The scratch of one agents table's avoidance step (grown as needed, never shrunk): the
    kernels allocate nothing."""

    def __init__(self):
        self._n = -1
        self._cells = -1
        self._obstacles = None  # (key, grid)

    def _scratch(self, n, cells, max_neighbours):
        if n > self._n:
            self.cell_of = np.zeros(n, np.int32)
            self.order = np.zeros(n, np.int32)
            self.spos = np.zeros((n, 2))
            self.svel = np.zeros((n, 2))
            self.srad = np.zeros(n)
            self.spref = np.zeros((n, 2))
            self.smax = np.zeros(n)
            self._n = n
        if cells + 1 > self._cells:
            self.cell_start = np.zeros(cells + 1, np.int32)
            self._cells = cells + 1
        chunks = max(1, get_num_threads() * CHUNKS_PER_THREAD)
        lines = MAX_OBSTACLE_LINES + max_neighbours
        if getattr(self, "lines", None) is None or self.lines.shape[:2] != (chunks, lines):
            self.lines = np.zeros((chunks, lines, 4))
            self.proj = np.zeros((chunks, lines, 4))
            self.nbr = np.zeros((chunks, max_neighbours), np.int32)
            self.nbr_d = np.zeros((chunks, lines))
            self.result = np.zeros((chunks, 4))

    def obstacles(self, seg, max_speed, radius, obstacle_horizon):
        """The obstacle grid of ``seg`` for agents of at most ``max_speed`` and ``radius`` looking
        ``obstacle_horizon`` seconds ahead (rebuilt when any of them changes its reach)."""
        reach = float(np.max(max_speed)) * obstacle_horizon + float(np.max(radius)) if len(seg) else 0.0
        key = (id(seg), len(seg), round(reach, 6))
        if self._obstacles is None or self._obstacles[0] != key:
            self._obstacles = (key, obstacle_grid(seg, reach, max(reach, 0.5)))
        return self._obstacles[1]


def avoid(position, velocity, radius, preferred, max_speed, new_velocity, segments, *, dt: float,
          neighbour_distance: float, max_neighbours: int, horizon: float, obstacle_horizon: float,
          scratch: Avoidance) -> None:
    """ORCA over ``n`` agents: ``new_velocity (n, 2)`` := each agent's permitted velocity closest to
    ``preferred (n, 2)``, at most ``max_speed``, given ``position, velocity (n, 2)``,
    ``radius (n,)`` and the obstacle ``segments (S, 5)`` (ax, az, bx, bz, radius)."""
    n = position.shape[0]
    if n == 0:
        return
    grid = grid_shape(_bounds(position), neighbour_distance, max(4 * n, 1024))
    x0, z0, cell, nx, nz = grid
    scratch._scratch(n, nx * nz, max_neighbours)
    s = scratch
    _bin(position, velocity, radius, x0, z0, cell, nx, nz, s.cell_of[:n], s.cell_start, s.order[:n],
         s.spos[:n], s.svel[:n], s.srad[:n])
    _gather(s.order[:n], preferred, max_speed, s.spref[:n], s.smax[:n])
    og_start, og_items, ox0, oz0, ocell, onx, onz = scratch.obstacles(segments, max_speed, radius, obstacle_horizon)
    _orca(s.order[:n], s.spos[:n], s.svel[:n], s.srad[:n], s.cell_start, x0, z0, cell, nx, nz,
          s.spref[:n], s.smax[:n], segments, og_start, og_items, ox0, oz0, ocell, onx, onz,
          float(neighbour_distance), int(max_neighbours), float(horizon), float(obstacle_horizon), float(dt),
          s.lines, s.proj, s.nbr, s.nbr_d, s.result, new_velocity)

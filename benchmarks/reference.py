"""Reference implementations the benchmark compares against (not used by the world).

- :func:`skin_before`: the skinning stage as it was before the blocked kernel (a palette column
  ``(n, P, 3, 4)`` written by one kernel, then one scalar loop per character and vertex).
- :func:`naive_frame`: the whole frame for one character in plain numpy, the obvious way.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_JIT = {"cache": True, "nogil": True, "fastmath": True}


def skin_before(table, skin_matrices) -> None:
    """The previous ``skin_meshes``: ``skin_matrices (>= n, P, 3, 4) float32`` is its palette column."""
    n = table.count
    c = table.columns
    rt = table.runtime
    skin = skin_matrices[:n]
    _palette(c["world_matrices"][:n], rt.palette_joints, rt.palette_inverse_bind, skin)
    _skin(skin, rt.bind_positions, rt.bind_normals, rt.influence_joints, rt.influence_weights, c["vertices"][:n],
          c["normals"][:n])
@njit(parallel=True, **_JIT)
def _palette(model, palette_joints, inverse_bind, out):
    n = model.shape[0]
    for i in prange(n):
        for p in range(palette_joints.shape[0]):
            a = model[i, palette_joints[p]]
            b = inverse_bind[p]
            for r in range(3):
                a0, a1, a2, a3 = a[r, 0], a[r, 1], a[r, 2], a[r, 3]
                out[i, p, r, 0] = a0 * b[0, 0] + a1 * b[1, 0] + a2 * b[2, 0]
                out[i, p, r, 1] = a0 * b[0, 1] + a1 * b[1, 1] + a2 * b[2, 1]
                out[i, p, r, 2] = a0 * b[0, 2] + a1 * b[1, 2] + a2 * b[2, 2]
                out[i, p, r, 3] = a0 * b[0, 3] + a1 * b[1, 3] + a2 * b[2, 3] + a3


@njit(parallel=True, **_JIT)
def _skin(skin, positions, normals, joints, weights, out_pos, out_nrm):
    # float32 throughout and no branch on zero weights: padded influences cost a multiply-add.
    n = skin.shape[0]
    nv, nk = joints.shape
    zero = np.float32(0.0)
    for i in prange(n):
        pal = skin[i]
        op = out_pos[i]
        on = out_nrm[i]
        for v in range(nv):
            w = weights[v, 0]
            b = pal[joints[v, 0]]
            m00, m01, m02, m03 = w * b[0, 0], w * b[0, 1], w * b[0, 2], w * b[0, 3]
            m10, m11, m12, m13 = w * b[1, 0], w * b[1, 1], w * b[1, 2], w * b[1, 3]
            m20, m21, m22, m23 = w * b[2, 0], w * b[2, 1], w * b[2, 2], w * b[2, 3]
            for k in range(1, nk):
                w = weights[v, k]
                b = pal[joints[v, k]]
                m00 += w * b[0, 0]
                m01 += w * b[0, 1]
                m02 += w * b[0, 2]
                m03 += w * b[0, 3]
                m10 += w * b[1, 0]
                m11 += w * b[1, 1]
                m12 += w * b[1, 2]
                m13 += w * b[1, 3]
                m20 += w * b[2, 0]
                m21 += w * b[2, 1]
                m22 += w * b[2, 2]
                m23 += w * b[2, 3]
            x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
            op[v, 0] = m00 * x + m01 * y + m02 * z + m03
            op[v, 1] = m10 * x + m11 * y + m12 * z + m13
            op[v, 2] = m20 * x + m21 * y + m22 * z + m23
            x, y, z = normals[v, 0], normals[v, 1], normals[v, 2]
            nx = m00 * x + m01 * y + m02 * z
            ny = m10 * x + m11 * y + m12 * z
            nz = m20 * x + m21 * y + m22 * z
            length2 = nx * nx + ny * ny + nz * nz
            inv = np.float32(1.0) / np.sqrt(length2) if length2 > zero else zero
            on[v, 0] = nx * inv
            on[v, 1] = ny * inv
            on[v, 2] = nz * inv


class NaivePipeline:
    """The frame, character by character, in plain numpy (float64; the effects' own functions).

    Built from a table's current state (looping clocks, no phase sync, "blend" layers only: what
    the harness's workloads use). :meth:`step` advances its own copy of the clocks and returns
    nothing; :attr:`vertices` and :attr:`normals` ``(n, V, 3)`` hold the last frame.
    """

    def __init__(self, table):
        n = table.count
        c = table.columns
        self.rt = rt = table.runtime
        self.n = n
        self.clip = c["layer_clip"][:n].copy()
        self.time = c["layer_time"][:n].copy()
        self.speed = c["layer_speed"][:n].astype(np.float64)
        self.weight = c["layer_weight"][:n].astype(np.float64)
        self.placement = c["placement"][:n].astype(np.float64)
        self.groups = [g for g in table.effects]
        self.rows_of = {}
        for g in self.groups:
            for r, i in enumerate(g.rows):
                self.rows_of.setdefault(int(i), []).append((g, r))
        mesh = rt.model.mesh
        self.inverse_bind = mesh.palette_inverse_bind.astype(np.float64)
        self.vertices = np.zeros((n, rt.num_vertices, 3))
        self.normals = np.zeros((n, rt.num_vertices, 3))

    def _sample(self, clip, t, j, ch, rest):
        rt = self.rt
        k0 = rt.track_key_start[clip, j, ch]
        if k0 < 0:
            return rest.astype(np.float64)
        count = rt.track_key_count[clip, j, ch]
        v0 = rt.track_value_start[clip, j, ch]
        interp = rt.track_interp[clip, j, ch]
        times = rt.times[k0:k0 + count].astype(np.float64)
        width = 4 if ch == 1 else 3
        cubic = interp == 2

        def key(k):
            return rt.values[v0 + (3 * k + 1 if cubic else k), :width].astype(np.float64)

        if count == 1 or t <= times[0]:
            v = key(0)
        elif t >= times[-1]:
            v = key(count - 1)
        else:
            k = int(np.searchsorted(times, t, side="right") - 1)
            s = (t - times[k]) / (times[k + 1] - times[k])
            if interp == 0:
                v = key(k)
            elif not cubic:
                a, b = key(k), key(k + 1)
                if ch == 1:
                    d = float(a @ b)
                    if d < 0:
                        b, d = -b, -d
                    if d > 0.9995:
                        v = a + s * (b - a)
                    else:
                        th = math.acos(min(d, 1.0))
                        v = (math.sin((1 - s) * th) * a + math.sin(s * th) * b) / math.sin(th)
                else:
                    v = a + s * (b - a)
            else:
                dt = times[k + 1] - times[k]
                s2, s3 = s * s, s * s * s
                v = ((2 * s3 - 3 * s2 + 1) * key(k) + (s3 - 2 * s2 + s) * dt * rt.values[v0 + 3 * k + 2, :width]
                     + (-2 * s3 + 3 * s2) * key(k + 1) + (s3 - s2) * dt * rt.values[v0 + 3 * (k + 1), :width])
        if ch == 1:
            v = v / np.linalg.norm(v)
        return v

    @staticmethod
    def _trs(t, q, s):
        x, y, z, w = q
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        m = np.eye(4)
        m[:3, :3] = r * np.asarray(s)[None, :]
        m[:3, 3] = t
        return m

    def step(self, dt: float, world_time: float) -> None:
        rt = self.rt
        nj = rt.num_joints
        parents = rt.parents
        mesh = rt.model.mesh
        pos_h = np.concatenate([mesh.positions.astype(np.float64), np.ones((mesh.num_vertices, 1))], axis=1)
        bind_n = mesh.normals.astype(np.float64)
        for i in range(self.n):
            # clocks (looping)
            for layer in range(self.clip.shape[1]):
                c = self.clip[i, layer]
                if c >= 0:
                    d = rt.durations[c]
                    t = self.time[i, layer] + self.speed[i, layer] * dt
                    self.time[i, layer] = t - d * math.floor(t / d) if d > 0 else 0.0
            # sample and blend
            total = 0.0
            lt = np.zeros((nj, 3))
            ls = np.zeros((nj, 3))
            lq = np.zeros((nj, 4))
            first = None
            for layer in range(self.clip.shape[1]):
                c = self.clip[i, layer]
                w = self.weight[i, layer]
                if c < 0 or w <= 0:
                    continue
                t = self.time[i, layer]
                st = np.array([self._sample(c, t, j, 0, rt.rest_translation[j]) for j in range(nj)])
                sq = np.array([self._sample(c, t, j, 1, rt.rest_rotation[j]) for j in range(nj)])
                ss = np.array([self._sample(c, t, j, 2, rt.rest_scale[j]) for j in range(nj)])
                if first is None:
                    first = sq
                else:
                    sq = np.where(np.sum(sq * first, axis=1, keepdims=True) < 0, -sq, sq)
                total += w
                lt += w * st
                ls += w * ss
                lq += w * sq
            if first is None:
                lt, lq, ls = (rt.rest_translation.astype(np.float64), rt.rest_rotation.astype(np.float64),
                              rt.rest_scale.astype(np.float64))
            else:
                lt, ls = lt / total, ls / total
                lq = lq / np.linalg.norm(lq, axis=1, keepdims=True)
            phase = 0.0
            c0 = self.clip[i, 0]
            if c0 >= 0 and rt.durations[c0] > 0:
                phase = self.time[i, 0] / rt.durations[c0]
            effects = self.rows_of.get(i, ())
            # pre-effects, on float32 copies as the kernels see them
            t32, q32, s32 = lt.astype(np.float32), lq.astype(np.float32), ls.astype(np.float32)
            for g, r in effects:
                if g.kind.stage == "pre":
                    for k, j in enumerate(g.joints):
                        g.kind.function(world_time, phase, g.params[r], k, g.joint_data[k], t32[j], q32[j], s32[j])
            local = [self._trs(t32[j], q32[j], s32[j]) for j in range(nj)]
            # forward kinematics
            world = np.zeros((nj, 4, 4))
            for j in range(nj):
                world[j] = (self.placement[i] if parents[j] < 0 else world[parents[j]]) @ local[j]
            # post-effects and re-propagation
            for g, r in effects:
                if g.kind.stage == "post":
                    for k, j in enumerate(g.joints):
                        m = world[j].astype(np.float32)
                        g.kind.function(world_time, phase, g.params[r], k, g.joint_data[k], m)
                        world[j] = m
                        for e in range(g.descendant_start[k], g.descendant_start[k + 1]):
                            d = g.descendants[e]
                            world[d] = world[parents[d]] @ local[d]
            # skinning
            palette = world[mesh.palette_joints] @ self.inverse_bind
            out = np.zeros((mesh.num_vertices, 3))
            nrm = np.zeros((mesh.num_vertices, 3))
            for k in range(mesh.max_influences):
                m = palette[mesh.influence_joints[:, k]]
                w = mesh.influence_weights[:, k].astype(np.float64)[:, None]
                out += w * np.einsum("vij,vj->vi", m[:, :3, :], pos_h)
                nrm += w * np.einsum("vij,vj->vi", m[:, :3, :3], bind_n)
            length = np.linalg.norm(nrm, axis=1, keepdims=True)
            self.vertices[i] = out
            self.normals[i] = np.where(length > 0, nrm / np.where(length > 0, length, 1.0), 0.0)

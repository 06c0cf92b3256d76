"""Frustum culling: which characters a camera can see, from their joints, conservatively.

A character's bounding sphere is centred on its deforming joints' bounding box and reaches the
farthest of them plus the model's **skin reach** (the farthest any vertex lies from a joint that
weighs on it, in that joint's bind frame) times the joints' largest scale: a skinned vertex is a
weighted mean of points each that close to its joint, so the posed mesh stays inside (for joints
without shear). A sphere wholly outside one of the six planes of the
camera's frustum is culled. Nothing that can show is culled, so a frame drawn with culling is
the frame drawn without it, pixel for pixel (tested); the saving is the vertices not skinned,
uploaded or drawn.

:func:`in_view` is what the renderer draws (``Renderer(culling=True)``) and what a run skins
(``[level_of_detail] culling``: characters out of view this frame keep their last mesh,
:meth:`oslecs.World.set_skinning`). A run decides before the step, from the previous frame's
joints, with a margin of twice each character's last move, and re-skins at once the few that
turn out to be visible with a mesh that is not of their current pose (:class:`ViewDetail`; with
reduced update rates too). The same class picks each character's mesh level (:mod:`oslecs.lod`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit, prange

from .impostors import IMPOSTOR, IMPOSTOR_SHARE, dominant_layers
from .lod import HYSTERESIS, choose_levels

__all__ = ["frustum_planes", "in_view", "skin_reach", "spheres", "ViewDetail"]

#: Relative slack added to every sphere (float32 joints, the rasteriser's edge rules).
SLACK = 0.02


def frustum_planes(camera, aspect: float) -> np.ndarray:
    """``(6, 4)``: the camera's frustum planes ``(a, b, c, d)``, inside where ``a x + b y + c z + d
    >= 0`` in world space, normals of unit length (left, right, bottom, top, near, far)."""
    m = camera.projection_matrix(aspect) @ camera.view_matrix()
    rows = np.stack([m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1], m[3] + m[2], m[3] - m[2]])
    return rows / np.linalg.norm(rows[:, :3], axis=1, keepdims=True)


@lru_cache(maxsize=64)
def _reach(model) -> float:
    mesh = model.mesh
    if mesh is None or mesh.num_vertices == 0:
        return 0.0
    v = np.concatenate([np.asarray(mesh.positions, np.float64), np.ones((mesh.num_vertices, 1))], axis=1)
    inv = np.asarray(mesh.palette_inverse_bind, np.float64)
    reach = 0.0
    for k in range(mesh.influence_joints.shape[1]):  # every influence that weighs: a blend stays inside
        used = np.asarray(mesh.influence_weights[:, k]) > 0
        if np.any(used):
            local = np.einsum("vij,vj->vi", inv[np.asarray(mesh.influence_joints[used, k])], v[used])[:, :3]
            reach = max(reach, float(np.max(np.linalg.norm(local, axis=1))))
    return reach


def skin_reach(model) -> float:
    """The farthest a vertex of ``model`` lies from a joint that weighs on it, in that joint's bind
    frame (unscaled): posed, it is at most this times the joint's scale from the joint."""
    return _reach(model)


def spheres(world, model, *, scales: bool = False) -> tuple:
    """``(centres (n, 3), radii (n,))`` world-space bounding spheres of ``model``'s characters (in
    row order) from their current joints (those the mesh uses): the joints' box centre, out to the
    farthest joint plus :func:`skin_reach` times the largest scale among those joints (one
    parallel kernel over the rows); with ``scales``, that scale ``(n,)`` as well."""
    m = world.joint_world_matrices(model)
    n = len(m)
    if n == 0:
        return (np.zeros((0, 3)), np.zeros(0)) + ((np.zeros(0),) if scales else ())
    palette = _palette(model, m.shape[1])  # cached per model
    centre, radius, scale = np.empty((n, 3)), np.empty(n), np.empty(n)
    _spheres(m, palette, skin_reach(model) * (1.0 + SLACK), 1.0 + SLACK, centre, radius, scale)
    return (centre, radius, scale) if scales else (centre, radius)


@lru_cache(maxsize=64)
def _palette(model, joints: int) -> np.ndarray:
    """The joints the mesh uses (every joint without a mesh)."""
    if model.mesh is None:
        return np.arange(joints, dtype=np.int64)
    return np.unique(np.asarray(model.mesh.palette_joints)).astype(np.int64)


@njit(parallel=True, nogil=True, cache=True)
def _spheres(m, palette, reach, slack, centre, radius, scale):
    for i in prange(m.shape[0]):
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        scale2 = 0.0
        for q in range(palette.shape[0]):
            j = palette[q]
            x, y, z = float(m[i, j, 0, 3]), float(m[i, j, 1, 3]), float(m[i, j, 2, 3])
            lo0, lo1, lo2 = min(lo0, x), min(lo1, y), min(lo2, z)
            hi0, hi1, hi2 = max(hi0, x), max(hi1, y), max(hi2, z)
            for c in range(3):  # the largest column norm of the joint's linear part
                s = float(m[i, j, 0, c]) ** 2 + float(m[i, j, 1, c]) ** 2 + float(m[i, j, 2, c]) ** 2
                scale2 = max(scale2, s)
        cx, cy, cz = (lo0 + hi0) / 2, (lo1 + hi1) / 2, (lo2 + hi2) / 2
        r2 = 0.0
        for q in range(palette.shape[0]):
            j = palette[q]
            dx, dy, dz = float(m[i, j, 0, 3]) - cx, float(m[i, j, 1, 3]) - cy, float(m[i, j, 2, 3]) - cz
            r2 = max(r2, dx * dx + dy * dy + dz * dz)
        centre[i, 0], centre[i, 1], centre[i, 2] = cx, cy, cz
        radius[i] = math.sqrt(r2) * slack + reach * math.sqrt(scale2)
        scale[i] = math.sqrt(scale2)


def in_view(world, model, camera, aspect: float, *, margin=0.0, planes=None, bounds=None) -> np.ndarray:
    """``(n,) bool``: which of ``model``'s characters (row order) the camera may see; ``margin``
    (a number or one per row, world units) widens each sphere; ``bounds``: :func:`spheres`, if
    already made."""
    centre, radius = spheres(world, model) if bounds is None else bounds
    if not len(centre):
        return np.zeros(0, bool)
    planes = frustum_planes(camera, aspect) if planes is None else planes
    dist = centre @ planes[:, :3].T + planes[:, 3]
    return np.all(dist >= -(radius + np.asarray(margin, np.float64))[:, None], axis=1)


class ViewDetail:
    """A run's skinning fitted to one camera (:mod:`oslecs.runner`, the render benchmark):
    :meth:`before` a step turns skinning off for the characters out of view (``culling``) and
    picks each character's mesh level from the pixels its mesh's error would cover
    (``pixel_error``: :func:`oslecs.lod.choose_levels`, for models with levels); :meth:`after` it
    re-skins at once any visible character whose mesh, at its level, is not of its current pose.

    A mesh is current when the character was skinned at this step, or was left alone by it (held
    at a reduced update rate, not moved) with a mesh that was current before at the same level; a
    character whose skinning was off at a step, or whose level changed, is taken to have an old
    mesh from then on until it is skinned again (conservative: a held character culled while it did
    not move is re-skinned needlessly).

    Parameters
    ----------
    culling : bool
        Skip the skinning of characters out of view.
    pixel_error : float or None
        Largest projected error of a mesh level, in pixels of a frame ``height`` pixels high;
        None: every character at the full mesh.
    height : int
        The frame's height in pixels (with ``pixel_error`` or ``impostor_below_px``).
    impostor_below_px : float or None
        Characters whose bounding sphere's projected diameter is under this many pixels are
        drawn as impostors (:mod:`oslecs.impostors`) and not skinned (back to a mesh above
        :data:`oslecs.lod.HYSTERESIS` times as many); None: no impostors.
    impostor_share : float
        At most this share of the drawn characters' projected area (diameter squared) is drawn
        as impostors, the smallest characters first: a sprite keeps about 80-90% of a small
        character's silhouette pixels, so this bounds what impostors cost a frame's silhouette
        (:data:`oslecs.impostors.IMPOSTOR_SHARE`).
    """

    def __init__(self, culling: bool = True, pixel_error: float | None = None, height: int = 720,
                 impostor_below_px: float | None = None, impostor_share: float = IMPOSTOR_SHARE):
        self.culling = bool(culling)
        self.pixel_error = None if pixel_error is None else float(pixel_error)
        self.impostor_below_px = None if impostor_below_px is None else float(impostor_below_px)
        self.impostor_share = float(impostor_share)
        self.height = int(height)
        self._centres = {}  # id(model) -> (n, 3) sphere centres at the last step
        self._stale = {}  # id(model) -> (entity ids (n,), mesh not of the current pose (n,) bool)
        self._levels = {}  # id(model) -> (entity ids (n,), level at the last step (n,))
        self.culled = 0  # characters not skinned, last step
        self.missed = 0  # characters re-skinned after a step, over the run
        self.level_counts = {}  # model name -> characters at each level, last step

    def before(self, world, camera, aspect: float) -> None:
        planes = frustum_planes(camera, aspect)
        self.culled = 0
        self.level_counts = {}
        view = camera.view_matrix()
        focal = 0.5 * self.height / math.tan(math.radians(float(camera.yfov_deg)) / 2)
        for model in world.models:
            n = world.count(model)
            if not n or model.mesh is None:
                continue
            centre, radius, scale = spheres(world, model, scales=True)
            if self.culling:
                last = self._centres.get(id(model))
                # twice each one's last move (or its radius, not knowing it): it moves about as much again
                margin = 2.0 * np.linalg.norm(centre - last, axis=1) if last is not None and len(last) == n else radius
                self._centres[id(model)] = centre
                seen = in_view(world, model, camera, aspect, margin=margin, planes=planes, bounds=(centre, radius))
                world.set_skinning(world.ids(model), seen)
                self.culled += int(n - seen.sum())
            rt = world.table(model).runtime
            levels_on = self.pixel_error is not None and rt.levels
            far_on = self.impostor_below_px is not None and len(rt.clip_names)
            if not (levels_on or far_on):
                continue
            depth = np.maximum(-(centre @ view[2, :3] + view[2, 3]) - radius, float(camera.znear))
            current = world.mesh_levels(model)
            if levels_on:
                per_unit = focal * scale * _bind_scale(model) / depth
                levels = choose_levels(rt.level_errors, per_unit, np.maximum(current, 0), self.pixel_error)
            else:
                levels = np.zeros(n, np.int8)
            if far_on:
                pixels = 2.0 * radius * focal / depth
                limit = np.where(current == IMPOSTOR, self.impostor_below_px,
                                 self.impostor_below_px / HYSTERESIS)
                far = pixels < limit
                far &= dominant_layers(world.table(model), n)[0] >= 0  # a sprite shows a clip: not the rest pose
                if self.impostor_share < 1.0:  # the smallest first, up to a share of the area in view
                    drawn = in_view(world, model, camera, aspect, planes=planes, bounds=(centre, radius))
                    area = np.where(drawn, pixels * pixels, 0.0)
                    pick = np.flatnonzero(far & drawn)
                    pick = pick[np.argsort(pixels[pick], kind="stable")]
                    over = pick[np.cumsum(area[pick]) > self.impostor_share * area.sum()]
                    far[over] = False
                levels = np.where(far, IMPOSTOR, levels).astype(np.int8)
            world.set_mesh_level(world.ids(model), levels)
            counts = np.bincount(levels + 1, minlength=len(rt.levels) + 2).tolist()
            self.level_counts[model.name] = counts[1:] + [counts[0]]  # levels 0..L, then impostors

    def _known(self, store, model, ids, missing) -> np.ndarray:
        known = store.get(id(model))
        if known is None:
            return np.full(len(ids), missing)
        old_ids, old = known
        if len(old_ids) == len(ids) and np.array_equal(old_ids, ids):
            return old
        at = {int(e): k for k, e in enumerate(old_ids)}
        return np.array([old[at[int(e)]] if int(e) in at else missing for e in ids], old.dtype)

    def after(self, world, camera, aspect: float) -> None:
        from systems.skinning import skin_meshes
        from systems.update_rate import ALL_ROWS, skin_rows

        planes = frustum_planes(camera, aspect)
        for model in world.models:
            n = world.count(model)
            if not n or model.mesh is None:
                continue
            table = world.table(model)
            ids = world.ids(model)
            enabled = table.columns["skin_enabled"][:n] != 0
            level = table.columns["mesh_level"][:n].copy()
            skinned = np.zeros(n, bool)
            rows = skin_rows(table)
            if rows is ALL_ROWS:
                skinned[:] = True
            else:
                skinned[rows] = True
            skinned &= enabled
            moved = self._known(self._levels, model, ids, -2) != level  # a new level: its mesh is old
            skinned &= level != IMPOSTOR
            borrowed = np.zeros(n, bool)  # drawn from their leader's mesh (World.set_instanced_sharing)
            borrowed[world.instanced(model)[0]] = True
            skinned &= ~borrowed
            stale = ~(skinned | (enabled & ~moved & ~self._known(self._stale, model, ids, False)))
            late = stale & ~borrowed & (level != IMPOSTOR) & in_view(world, model, camera, aspect, planes=planes)
            if late.any():
                rows_late = np.flatnonzero(late).astype(np.int64)
                world.set_skinning(ids[late], True)
                due, skin_due = table.due, table.skin_due
                table.due, table.skin_due = (n, rows_late), None  # skin exactly these rows, now
                try:
                    skin_meshes(table)
                finally:
                    table.due, table.skin_due = due, skin_due
                stale[late] = False
                self.missed += int(late.sum())
            self._stale[id(model)] = (ids.copy(), stale)
            self._levels[id(model)] = (ids.copy(), level)


@lru_cache(maxsize=64)
def _bind_scale(model) -> float:
    """The largest scale of the mesh's inverse bind matrices: bind-pose units to a joint's."""
    inv = np.asarray(model.mesh.palette_inverse_bind, np.float64)[:, :3, :3]
    return float(np.sqrt(np.max(np.sum(inv ** 2, axis=1)))) if len(inv) else 1.0

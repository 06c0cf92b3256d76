"""Mesh levels of detail: simplified copies of a model's skinned mesh, made once and cached on disk.

A level keeps every primitive (material) apart and is made of **original vertices only**: each
primitive is welded by position (UV and normal seams joined), simplified by quadric edge
collapse (fast-simplification, ``preserve_border``: open borders, where a primitive meets
another material, stay as they are), and each vertex it keeps is the original vertex nearest the
simplifier's point, with that vertex's skin weights, UVs, colour and normal. Triangles keep the
corners' seams: a corner takes, among the original vertices at its kept position, the one whose
UV (then normal) is closest to its own. So a level is skinned by the same kernel, with the same
palette, as the full mesh, and is cheap to store: per level, the original vertex of each of its
vertices and its triangles.

Each level records its **error**: for every original vertex, its distance to the level's
triangles around the vertex it collapsed into (an upper bound of its distance to the level's
surface), the largest of them, in the mesh's bind-pose units. A character is drawn at the
coarsest level whose error, projected, stays under a fraction of a pixel
(:func:`choose_levels`, with hysteresis).

Levels are cached in ``$OSLECS_CACHE_DIR`` (default ``$XDG_CACHE_HOME/oslecs``, i.e.
``~/.cache/oslecs``), under ``lod/``, keyed by the mesh's content (positions, triangles,
primitives), the ratios asked for and the simplifier's version: a second run, or another scene
with the same model, does not simplify again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
from numba import njit

from .errors import ApiError, FormatWarning
from .model import Model, Primitive, SkinnedMesh

__all__ = ["MeshLevel", "build_levels", "with_mesh_levels", "choose_levels", "cache_dir", "MAX_LEVELS"]

#: At most this many simplified levels per model (each halves the triangles of the one before).
MAX_LEVELS = 6
#: A primitive is not simplified below this many triangles.
MIN_TRIANGLES = 12
#: Bumped whenever what a cached level holds, or how it is made, changes.
_FORMAT = 1


@dataclasses.dataclass(frozen=True, eq=False)
class MeshLevel:
    """One simplified level of a model's mesh.

    Attributes
    ----------
    mesh : SkinnedMesh
        Same palette as the model's mesh; vertices are original ones (``mesh.positions ==
        full.positions[source]``), with their weights, UVs, colours and normals.
    source : (V_l,) int32
        The original vertex of each of the level's vertices.
    error : float
        Largest distance of an original vertex from the level's surface near it (an upper
        bound), bind-pose units.
    ratio : float
        Triangles asked for, as a fraction of the full mesh's.
    """

    mesh: SkinnedMesh
    source: np.ndarray
    error: float
    ratio: float


def cache_dir() -> Path:
    """Where levels are cached: ``$OSLECS_CACHE_DIR``, else ``$XDG_CACHE_HOME/oslecs``, else
    ``~/.cache/oslecs``."""
    root = os.environ.get("OSLECS_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "oslecs"


def _simplifier():
    try:
        import fast_simplification
    except ImportError as exc:  # a dependency of oslecs; missing only in a broken install
        raise ApiError("mesh levels need the fast-simplification package (pip install fast-simplification), "
                       "or [level_of_detail] mesh_levels = 0") from exc
    return fast_simplification


def _key(mesh: SkinnedMesh, ratios) -> str:
    fs = _simplifier()
    h = hashlib.sha256()
    h.update(f"oslecs-lod {_FORMAT} fast-simplification {getattr(fs, '__version__', '?')} "
             f"{[float(r) for r in ratios]}".encode())
    for a in (mesh.positions, mesh.normals, mesh.uvs, mesh.influence_joints, mesh.influence_weights):
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    for p in mesh.primitives:
        h.update(f"{p.vertex_start} {p.vertex_count} {len(p.triangles)}".encode())
        h.update(np.ascontiguousarray(p.triangles).tobytes())
    return h.hexdigest()[:32]


# --------------------------------------------------------------------------------------------
# simplification
# --------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _point_triangle(p, a, b, c):
    """Squared distance from point p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0.0 and d2 <= 0.0:
        q = a
    else:
        bp = p - b
        d3, d4 = ab @ bp, ac @ bp
        if d3 >= 0.0 and d4 <= d3:
            q = b
        else:
            vc = d1 * d4 - d3 * d2
            if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
                q = a + ab * (d1 / (d1 - d3))
            else:
                cp = p - c
                d5, d6 = ab @ cp, ac @ cp
                if d6 >= 0.0 and d5 <= d6:
                    q = c
                else:
                    vb = d5 * d2 - d1 * d6
                    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
                        q = a + ac * (d2 / (d2 - d6))
                    else:
                        va = d3 * d6 - d5 * d4
                        if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
                            q = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))
                        else:
                            den = va + vb + vc
                            if den == 0.0:  # a degenerate triangle: its nearest corner
                                q = a
                            else:
                                q = a + ab * (vb / den) + ac * (vc / den)
    d = p - q
    return d @ d


@njit(cache=True, nogil=True)
def _ring_error(points, target, kept, tris, ring_start, ring):
    """Largest distance of ``points[v]`` to the triangles ``tris`` (of positions ``kept``) around
    the vertex ``target[v]`` it collapsed into; a vertex whose target has no triangle is skipped."""
    worst = 0.0
    for v in range(points.shape[0]):
        k = target[v]
        best = np.inf
        for r in range(ring_start[k], ring_start[k + 1]):
            t = ring[r]
            d = _point_triangle(points[v], kept[tris[t, 0]], kept[tris[t, 1]], kept[tris[t, 2]])
            best = min(best, d)
        if best < np.inf:
            worst = max(worst, best)
    return np.sqrt(worst)


def _simplify_primitive(mesh: SkinnedMesh, prim: Primitive, ratio: float):
    """``(source vertices (V_l,) int64, triangles (T_l, 3) int64 into them, error)`` of one
    primitive at ``ratio`` of its triangles; indices are the mesh's (not the primitive's)."""
    fs = _simplifier()
    start, count = prim.vertex_start, prim.vertex_count
    tri = np.asarray(prim.triangles, np.int64) + start
    pos = np.asarray(mesh.positions, np.float64)
    if len(tri) <= MIN_TRIANGLES or ratio >= 1.0:
        used = np.unique(tri)
        return used, tri, 0.0
    local = pos[start:start + count]
    _, first, weld = np.unique(local, axis=0, return_index=True, return_inverse=True)
    weld = weld.reshape(-1)
    welded = local[first]
    wt = weld[tri - start]
    good = (wt[:, 0] != wt[:, 1]) & (wt[:, 1] != wt[:, 2]) & (wt[:, 0] != wt[:, 2])
    tri, wt = tri[good], wt[good]
    if len(wt) <= MIN_TRIANGLES:
        return np.unique(tri), tri, 0.0
    target = max(MIN_TRIANGLES, int(round(ratio * len(wt))))
    points, _, collapses = fs.simplify(welded, wt, target_count=target, return_collapses=True, preserve_border=True)
    _, _, cluster = fs.replay_simplification(welded, wt, collapses)  # welded vertex -> kept vertex
    cluster = np.asarray(cluster, np.int64)
    corners = cluster[wt]
    keep = (corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2]) & (corners[:, 0] != corners[:, 2])
    tri, corners = tri[keep], corners[keep]
    k = len(points)
    # the welded vertex of each cluster nearest the simplifier's point
    d = np.linalg.norm(welded - np.asarray(points)[cluster], axis=1)
    order = np.lexsort((d, cluster))
    rep = np.full(k, -1, np.int64)
    firsts = order[np.r_[True, cluster[order][1:] != cluster[order][:-1]]]
    rep[cluster[firsts]] = firsts
    # the original (split) vertices at each welded position, padded to the most any has
    splits = np.argsort(weld, kind="stable")
    counts = np.bincount(weld, minlength=len(welded))
    width = int(counts.max())
    offs = np.r_[0, np.cumsum(counts)[:-1]]
    table = np.full((len(welded), width), -1, np.int64)
    slot = np.arange(count) - offs[weld[splits]]
    table[weld[splits], slot] = splits + start
    # each corner: among the originals at its cluster's kept position, the nearest in UV, then normal
    mine = tri.reshape(-1)
    cand = table[rep[corners.reshape(-1)]]  # (3T, width)
    valid = cand >= 0
    cs = np.where(valid, cand, mine[:, None])
    cost = np.zeros(cs.shape)
    if mesh.uvs is not None:
        uv = np.asarray(mesh.uvs, np.float64)
        cost += 1e3 * np.sum((uv[cs] - uv[mine][:, None]) ** 2, axis=2)
    nrm = np.asarray(mesh.normals, np.float64)
    cost += np.sum((nrm[cs] - nrm[mine][:, None]) ** 2, axis=2)
    cost[~valid] = np.inf
    chosen = cs[np.arange(len(cs)), np.argmin(cost, axis=1)].reshape(-1, 3)
    used = np.unique(chosen)
    # error: each welded vertex against the kept triangles around its cluster
    kept_pos = welded[rep]
    order = np.argsort(corners.reshape(-1), kind="stable")
    ring_start = np.r_[0, np.cumsum(np.bincount(corners.reshape(-1), minlength=k))].astype(np.int64)
    ring = (order // 3).astype(np.int64)
    error = float(_ring_error(welded, cluster, kept_pos, corners, ring_start, ring))
    return used, chosen, error


def build_levels(model: Model, levels: int = 4) -> tuple:
    """``levels`` simplified :class:`MeshLevel` of ``model``'s mesh, at 1/2, 1/4, ... of its
    triangles (each primitive at least :data:`MIN_TRIANGLES`), from the disk cache when there
    (:func:`cache_dir`). Levels that would not be smaller than the one before are left out."""
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or not 0 <= levels <= MAX_LEVELS:
        raise ApiError(f"mesh_levels: expected a whole number of levels in 0..{MAX_LEVELS}, got {levels!r}")
    mesh = model.mesh
    if levels == 0 or mesh is None or mesh.num_triangles <= 2 * MIN_TRIANGLES:
        return ()
    ratios = tuple(0.5 ** (k + 1) for k in range(int(levels)))
    path = cache_dir() / "lod" / f"{_key(mesh, ratios)}.npz"
    made = _read(path, mesh, ratios)
    if made is None:
        made = [_simplify(mesh, r) for r in ratios]
        _write(path, made)
    out, last = [], mesh.num_triangles
    for ratio, (source, tris, error) in zip(ratios, made):
        level = _level(mesh, source, tris, error, ratio)
        if level.mesh.num_triangles >= 0.9 * last:
            break
        out.append(level)
        last = level.mesh.num_triangles
    return tuple(out)


def _simplify(mesh, ratio):
    sources, tris, error = [], [], 0.0
    for prim in mesh.primitives:
        used, t, e = _simplify_primitive(mesh, prim, ratio)
        sources.append(used)
        tris.append(t)
        error = max(error, e)
    return sources, tris, error


def _level(mesh: SkinnedMesh, sources, tris, error, ratio) -> MeshLevel:
    """A MeshLevel from, per primitive, its original vertices and its triangles (mesh indices)."""
    prims, start = [], 0
    for prim, used, t in zip(mesh.primitives, sources, tris):
        local = np.searchsorted(used, np.asarray(t, np.int64).reshape(-1, 3))  # used is sorted
        prims.append(Primitive(prim.name, start, len(used), local, prim.material))
        start += len(used)
    source = np.concatenate(sources).astype(np.int64) if sources else np.zeros(0, np.int64)

    def pick(a):
        return None if a is None else np.asarray(a)[source]

    level = SkinnedMesh(positions=pick(mesh.positions), normals=pick(mesh.normals),
                        influence_joints=pick(mesh.influence_joints), influence_weights=pick(mesh.influence_weights),
                        palette_joints=mesh.palette_joints, palette_inverse_bind=mesh.palette_inverse_bind,
                        primitives=tuple(prims), uvs=pick(mesh.uvs), colors=pick(mesh.colors),
                        morphs=None if mesh.morphs is None else mesh.morphs.on_vertices(source))
    return MeshLevel(level, source.astype(np.int32), float(error), float(ratio))


def _read(path: Path, mesh, ratios):
    try:
        with np.load(path) as data:
            out = []
            for k in range(len(ratios)):
                sources = [data[f"l{k}_p{p}_v"] for p in range(len(mesh.primitives))]
                tris = [data[f"l{k}_p{p}_t"] for p in range(len(mesh.primitives))]
                out.append((sources, tris, float(data[f"l{k}_error"])))
            return out
    except FileNotFoundError:
        return None
    except Exception as exc:  # a damaged cache file: made again
        warnings.warn(f"{path}: unreadable mesh-level cache ({exc}); simplifying again", FormatWarning, stacklevel=3)
        return None


def _write(path: Path, made) -> None:
    """Write atomically (a temporary file renamed); a cache that cannot be written is not an error."""
    arrays = {}
    for k, (sources, tris, error) in enumerate(made):
        for p, (v, t) in enumerate(zip(sources, tris)):
            arrays[f"l{k}_p{p}_v"] = np.asarray(v, np.int32)
            arrays[f"l{k}_p{p}_t"] = np.asarray(t, np.int32)
        arrays[f"l{k}_error"] = np.float64(error)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass


def with_mesh_levels(model: Model, levels: int = 4) -> Model:
    """``model`` carrying ``levels`` simplified meshes (:func:`build_levels`; 0: none): a world
    skins each character at the level its ``mesh_level`` names (:meth:`oslecs.World.set_mesh_level`)."""
    if not isinstance(model, Model):
        raise ApiError(f"with_mesh_levels: expected an oslecs.Model, got {type(model).__name__}")
    return dataclasses.replace(model, levels=build_levels(model, levels))


# --------------------------------------------------------------------------------------------
# choosing a level
# --------------------------------------------------------------------------------------------
#: ``[level_of_detail] pixel_error``'s default: the largest projected error of a level, in pixels.
#: At 1 px a crowd of small characters (a 320x180 frame, CesiumMan 10-40 px tall) lost 4.6 % of
#: its silhouette pixels (IoU 0.954, under issue 23's budget of 0.97); at 0.5 px, 2.4 % (IoU 0.976).
PIXEL_ERROR = 0.5

#: A character moves to a coarser level only when that level's projected error is this much
#: under the tolerance (and back to a finer one as soon as its own is over it): no flicker
#: between two levels for a character at the switching distance.
HYSTERESIS = 1.25


def choose_levels(errors, pixels_per_unit, current, tolerance: float) -> np.ndarray:
    """``(n,) int8``: each character's level, the coarsest whose ``errors[k] * pixels_per_unit``
    is at most ``tolerance`` pixels, with hysteresis (:data:`HYSTERESIS`) from ``current``.

    ``errors (L + 1,)``: ascending, 0 first (the full mesh); ``pixels_per_unit (n,)``: pixels a
    bind-pose unit of the character covers on screen at its distance."""
    errors = np.asarray(errors, np.float64)
    px = errors[None, :] * np.asarray(pixels_per_unit, np.float64)[:, None]  # (n, L + 1)
    fine = (px <= tolerance).sum(axis=1) - 1  # errors ascend: the coarsest within the tolerance
    coarse = (px <= tolerance / HYSTERESIS).sum(axis=1) - 1
    cur = np.clip(np.asarray(current, np.int64), 0, len(errors) - 1)
    cur_ok = px[np.arange(len(cur)), cur] <= tolerance
    return np.where(cur_ok, np.maximum(cur, coarse), fine).astype(np.int8)

"""Props as Models: static meshes from any file trimesh reads, and procedural props, one rigid joint each.

A prop is an ordinary :class:`~oslecs.model.Model` (one joint called ``"root"`` at the origin,
every vertex rigidly bound to it with weight 1), so it is spawned, posed, skinned and rendered
like any character, and carried by another character with :meth:`oslecs.World.attach`.

- :func:`prop_from_mesh`: a ``trimesh.Trimesh`` or ``trimesh.Scene``, or a file trimesh loads
  (``.obj .stl .ply .off .glb ...``) as a static mesh: scene-graph transforms applied, one
  primitive per geometry, vertex colours, uvs, base colours and base-colour textures when the
  file has them. Units and axes are the file's.
- Procedural props (metres, +Y up, no third-party files; :data:`PROCEDURAL_PROPS` by name):
  :func:`box`, :func:`cylinder`, :func:`sphere`, :func:`capsule` (centred on the origin) and
  two composites whose origin is where a hand holds them: :func:`lantern` (hangs down, -Y) and
  :func:`sword` (blade up, +Y).

``trimesh`` is imported when a prop is built, not when oslecs is.
"""

from __future__ import annotations

import io
import math
import os

import numpy as np
from numpy.typing import ArrayLike

from .errors import ApiError, FormatError
from .model import Material, Model, Primitive, Skeleton, SkinnedMesh, Texture

#: Smoothing angle: edges sharper than this are shaded flat (the box's edges, a cylinder's rims).
SHARP_EDGE_DEG = 40.0
DEFAULT_COLOR = (0.7, 0.7, 0.72, 1.0)


def _skeleton() -> Skeleton:
    return Skeleton(names=("root",), parents=[-1], rest_translation=np.zeros((1, 3)),
                    rest_rotation=[[0.0, 0.0, 0.0, 1.0]], rest_scale=np.ones((1, 3)))


def rigid_model(name: str, parts, *, source: str = "", units: str = "m", metadata: dict | None = None) -> Model:
    """A one-joint Model of rigid parts.

    Parameters
    ----------
    parts : sequence of dict
        Each with ``positions (V, 3)``, ``triangles (T, 3)``, optional ``normals (V, 3)``,
        ``colors (V, 4)`` in 0..1, ``uvs (V, 2)``, ``material`` (a Material) or ``color``
        (rgba or rgb base colour) and ``name``; every part becomes one primitive.
    """
    from .procedural import vertex_normals

    pos, nrm, col, uv, prims = [], [], [], [], []
    start = 0
    any_colors = any(p.get("colors") is not None for p in parts)
    any_uvs = any(p.get("uvs") is not None for p in parts)
    for k, part in enumerate(parts):
        p = np.asarray(part["positions"], dtype=np.float64).reshape(-1, 3)
        tri = np.asarray(part["triangles"], dtype=np.int64).reshape(-1, 3)
        n = part.get("normals")
        n = vertex_normals(p, tri) if n is None else np.asarray(n, dtype=np.float64).reshape(-1, 3)
        c = part.get("colors")
        c = np.ones((len(p), 4)) if c is None else np.asarray(c, dtype=np.float64).reshape(len(p), 4)
        u = part.get("uvs")
        u = np.zeros((len(p), 2)) if u is None else np.asarray(u, dtype=np.float64).reshape(len(p), 2)
        material = part.get("material")
        if material is None:
            rgba = tuple(float(x) for x in part.get("color", DEFAULT_COLOR))
            material = Material(name=part.get("name", f"part_{k}"), base_color=rgba if len(rgba) == 4 else (*rgba, 1.0))
        prims.append(Primitive(name=part.get("name", f"{name}/{k}"), vertex_start=start, vertex_count=len(p),
                               triangles=tri, material=material))
        pos.append(p)
        nrm.append(n)
        col.append(c)
        uv.append(u)
        start += len(p)
    v = start
    if v == 0:
        raise ApiError(f"prop {name!r}: no vertices")
    mesh = SkinnedMesh(positions=np.concatenate(pos), normals=np.concatenate(nrm),
                       influence_joints=np.zeros((v, 1), np.int64), influence_weights=np.ones((v, 1)),
                       palette_joints=[0], palette_inverse_bind=np.eye(4)[None], primitives=tuple(prims),
                       uvs=np.concatenate(uv) if any_uvs else None, colors=np.concatenate(col) if any_colors else None)
    return Model(name=str(name), skeleton=_skeleton(), mesh=mesh, units=units, up_axis="+Y", source=source,
                 metadata={"prop": True, **(metadata or {})})


# -- meshes from files ---------------------------------------------------------------------------

def _shaded(mesh):
    """The mesh split along sharp edges, so flat faces stay flat and curved ones smooth."""
    import trimesh

    try:
        return trimesh.graph.smooth_shade(mesh, angle=math.radians(SHARP_EDGE_DEG))
    except Exception:  # noqa: BLE001 (degenerate input: fall back to trimesh's averaged normals)
        return mesh


def _png(image) -> bytes | None:
    if image is None:
        return None
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue()


def _part(mesh, name, scale):
    """One primitive's arrays from a trimesh.Trimesh (colours, uvs, material if it has them)."""
    visual = mesh.visual
    part = {"name": name, "triangles": np.asarray(mesh.faces)}
    kind = getattr(visual, "kind", None)
    if kind == "texture" and getattr(visual, "uv", None) is not None and len(visual.uv) == len(mesh.vertices):
        mat = visual.material
        base = getattr(mat, "baseColorFactor", None)
        if base is None:
            base = getattr(mat, "diffuse", None)
        base = DEFAULT_COLOR if base is None else tuple(np.asarray(base, np.float64).reshape(-1)[:4] / (
            255.0 if np.asarray(base).dtype.kind in "iu" else 1.0))
        image = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
        data = _png(image)
        tex = Texture(name=f"{name}/texture", mime_type="image/png", data=data) if data else None
        part["material"] = Material(name=getattr(mat, "name", None) or name, base_color=tuple(base), texture=tex)
        uv = np.asarray(visual.uv, np.float64).copy()
        uv[:, 1] = 1.0 - uv[:, 1]  # trimesh keeps OpenGL's bottom-up v; oslecs follows glTF (top-down)
        part["uvs"] = uv
        shaded = mesh
    else:
        shaded = _shaded(mesh)
        if kind == "vertex" and len(shaded.visual.vertex_colors) == len(shaded.vertices):
            part["colors"] = np.asarray(shaded.visual.vertex_colors, np.float64)[:, :4] / 255.0
        elif kind == "face":
            fc = np.asarray(visual.face_colors, np.float64)[:, :4] / 255.0
            if len(np.unique(fc, axis=0)) == 1:
                part["color"] = tuple(fc[0])
            else:  # per-face colours: one vertex per face corner
                shaded = mesh.copy()
                shaded.unmerge_vertices()
                part["colors"] = np.repeat(fc, 3, axis=0)
        part["triangles"] = np.asarray(shaded.faces)
    part["positions"] = np.asarray(shaded.vertices, np.float64) * scale
    part["normals"] = np.asarray(shaded.vertex_normals, np.float64)
    if len(part["triangles"]) == 0:
        return None
    return part


def prop_from_mesh(mesh, name: str | None = None, scale: float = 1.0) -> Model:
    """A static prop from a file trimesh loads or a ``trimesh.Trimesh`` / ``trimesh.Scene``.

    Parameters
    ----------
    mesh : str, os.PathLike, trimesh.Trimesh or trimesh.Scene
    name : str, optional
        Model name (default: the file's stem, or ``"prop"``).
    scale : float
        Uniform scale applied to the positions (file units to metres, say).

    Raises FormatError for a file trimesh cannot read or that holds no triangles.
    """
    import trimesh

    if not (np.isfinite(scale) and scale > 0):
        raise ApiError(f"prop_from_mesh: scale must be a positive number, got {scale!r}")
    source = ""
    if isinstance(mesh, (str, os.PathLike)):
        from .formats import check_readable

        path = check_readable(mesh)
        source = str(path)
        name = name or path.stem
        try:
            loaded = trimesh.load(str(path), force="scene")
        except Exception as e:  # noqa: BLE001 (trimesh raises many types for unreadable files)
            raise FormatError(path, f"trimesh cannot read it as a mesh: {type(e).__name__}: {e}") from None
    elif isinstance(mesh, (trimesh.Trimesh, trimesh.Scene)):
        loaded = mesh if isinstance(mesh, trimesh.Scene) else trimesh.Scene(mesh)
    else:
        raise ApiError(f"prop_from_mesh: expected a file path, trimesh.Trimesh or trimesh.Scene, got "
                       f"{type(mesh).__name__}")
    name = name or "prop"
    meshes = [m for m in loaded.dump(concatenate=False) if isinstance(m, trimesh.Trimesh) and len(m.faces)]
    parts = [p for k, m in enumerate(meshes) if (p := _part(m, f"{name}/{k}", float(scale))) is not None]
    if not parts:
        where = source or "<mesh>"
        raise FormatError(where, "holds no triangle mesh (points or lines only, or empty)")
    return rigid_model(name, parts, source=source, units="file units" if source else "m",
                       metadata={"generator": "oslecs.props.prop_from_mesh", "scale": float(scale)})


# -- procedural props ----------------------------------------------------------------------------

_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], np.float64)  # trimesh's +Z to +Y


def _moved(m, y=0.0, rotate=True):
    t = np.eye(4)
    t[1, 3] = y
    m.apply_transform(t @ _Y_UP if rotate else t)
    return m


def _pieces(name, pieces, generator):
    parts = []
    for k, (m, color, part_name) in enumerate(pieces):
        s = _shaded(m)
        parts.append({"name": f"{name}/{part_name}", "positions": s.vertices, "triangles": s.faces,
                      "normals": s.vertex_normals, "color": color})
    return rigid_model(name, parts, source=f"procedural:{generator}", metadata={"generator": f"oslecs.props.{generator}"})


def _positive(what, *values):
    for v in values:
        if not (isinstance(v, (int, float, np.number)) and np.isfinite(v) and v > 0):
            raise ApiError(f"{what}: sizes must be positive numbers, got {v!r}")


def box(size: ArrayLike = (0.3, 0.3, 0.3), color: ArrayLike = (0.72, 0.52, 0.3), name: str = "box") -> Model:
    """A box of ``size`` (x, y, z) metres centred on the origin (a crate by default)."""
    import trimesh

    size = tuple(np.broadcast_to(np.asarray(size, np.float64), (3,)))
    _positive("box", *size)
    return _pieces(name, [(trimesh.creation.box(extents=size), color, "box")], "box")


def cylinder(radius: float = 0.05, height: float = 0.3, color: ArrayLike = (0.55, 0.57, 0.62),
             name: str = "cylinder") -> Model:
    """A cylinder along +Y, centred on the origin."""
    import trimesh

    _positive("cylinder", radius, height)
    return _pieces(name, [(_moved(trimesh.creation.cylinder(radius, height, sections=24)), color, "cylinder")],
                   "cylinder")


def sphere(radius: float = 0.1, color: ArrayLike = (0.8, 0.25, 0.2), name: str = "sphere") -> Model:
    """A sphere centred on the origin (an icosphere of 642 vertices)."""
    import trimesh

    _positive("sphere", radius)
    return _pieces(name, [(trimesh.creation.icosphere(subdivisions=3, radius=radius), color, "sphere")], "sphere")


def capsule(radius: float = 0.05, height: float = 0.3, color: ArrayLike = (0.3, 0.5, 0.8),
            name: str = "capsule") -> Model:
    """A capsule along +Y, centred on the origin; ``height`` is the whole length, caps included."""
    import trimesh

    _positive("capsule", radius, height)
    if height < 2 * radius:
        raise ApiError(f"capsule: height {height} is less than the diameter {2 * radius}")
    m = trimesh.creation.capsule(height=height - 2 * radius, radius=radius, count=[24, 12])
    return _pieces(name, [(_moved(m), color, "capsule")], "capsule")


def lantern(height: float = 0.3, name: str = "lantern") -> Model:
    """A hand lantern: its origin is the top of the carrying ring, and it hangs down (-Y) from there.

    Dark metal frame (ring, cap, base, four posts) and a warm glass body; ``height`` is the whole
    height, ring included.
    """
    import trimesh

    _positive("lantern", height)
    k = height / 0.3
    metal, glass = (0.16, 0.16, 0.17), (1.0, 0.78, 0.32)
    ring = trimesh.creation.torus(0.03 * k, 0.006 * k, major_sections=24, minor_sections=8)
    ring.apply_translation([0, -0.03 * k, 0])  # upright in the xy plane, its top at the origin
    cap = _moved(trimesh.creation.cone(0.07 * k, 0.05 * k, sections=24), y=-0.11 * k)
    roof = _moved(trimesh.creation.cylinder(0.07 * k, 0.012 * k, sections=24), y=-0.116 * k)
    body = _moved(trimesh.creation.cylinder(0.05 * k, 0.14 * k, sections=24), y=-0.192 * k)
    base = _moved(trimesh.creation.cylinder(0.065 * k, 0.025 * k, sections=24), y=-0.2755 * k)
    posts = []
    for a in range(4):
        x, z = 0.058 * k * math.cos(a * math.pi / 2 + math.pi / 4), 0.058 * k * math.sin(a * math.pi / 2 + math.pi / 4)
        p = _moved(trimesh.creation.cylinder(0.005 * k, 0.15 * k, sections=8), y=-0.192 * k)
        p.apply_translation([x, 0, z])
        posts.append(p)
    frame = trimesh.util.concatenate([ring, cap, roof, base, *posts])
    return _pieces(name, [(frame, metal, "frame"), (body, glass, "glass")], "lantern")


def sword(length: float = 0.9, name: str = "sword") -> Model:
    """A sword held at the origin: the grip runs along +Y from -0.04 to 0.12 x (length / 0.9) m, the
    blade above the cross-guard, the pommel below the hand."""
    import trimesh

    _positive("sword", length)
    k = length / 0.9
    steel, leather, brass = (0.78, 0.8, 0.84), (0.3, 0.18, 0.1), (0.75, 0.6, 0.25)
    grip = _moved(trimesh.creation.cylinder(0.016 * k, 0.16 * k, sections=12), y=0.04 * k)
    pommel = trimesh.creation.icosphere(subdivisions=2, radius=0.026 * k)
    pommel.apply_translation([0, -0.055 * k, 0])
    guard = trimesh.creation.box(extents=(0.2 * k, 0.025 * k, 0.04 * k))
    guard.apply_translation([0, 0.13 * k, 0])
    blade = trimesh.creation.box(extents=(0.05 * k, 0.64 * k, 0.008 * k))
    blade.apply_translation([0, 0.46 * k, 0])
    tip = trimesh.Trimesh(vertices=[[-0.025 * k, 0.78 * k, -0.004 * k], [0.025 * k, 0.78 * k, -0.004 * k],
                                    [0.025 * k, 0.78 * k, 0.004 * k], [-0.025 * k, 0.78 * k, 0.004 * k],
                                    [0, 0.86 * k, 0]],
                          faces=[[0, 4, 1], [1, 4, 2], [2, 4, 3], [3, 4, 0], [0, 1, 2], [0, 2, 3]])
    metal = trimesh.util.concatenate([guard, pommel])
    return _pieces(name, [(trimesh.util.concatenate([blade, tip]), steel, "blade"), (grip, leather, "grip"),
                          (metal, brass, "guard")], "sword")


#: Procedural props by name, as scene files write them (``path = "procedural:lantern"``).
PROCEDURAL_PROPS = {"box": box, "cylinder": cylinder, "sphere": sphere, "capsule": capsule, "lantern": lantern,
                    "sword": sword}


def procedural_prop(name: str) -> Model:
    """The procedural prop called ``name`` (a key of :data:`PROCEDURAL_PROPS`) with its default size."""
    try:
        return PROCEDURAL_PROPS[name]()
    except KeyError:
        raise ApiError(f"no procedural prop {name!r}; known: {', '.join(PROCEDURAL_PROPS)}") from None

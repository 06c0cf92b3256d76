"""Offscreen rendering of a World's crowds (pyrender over EGL): skinned vertices streamed into shared GL buffers.

Every model of a world is one batch per mesh level (:mod:`oslecs.lod`; one for a model without
levels): the posed positions and normals of the characters at that level are copied each frame,
straight from the world's ``(N, V, 3)`` arrays, into two vertex buffers that every primitive
(material) of the level shares; each primitive is one pyrender primitive whose
index buffer repeats its triangles for every character slot, so a model costs one draw call per
material whatever the crowd size. Buffers are only re-created when a model's crowd outgrows
their capacity; per-character colours (vertex colours times tints) are rewritten only for rows
whose tint changed (rows move when characters are despawned).

This module and :mod:`oslecs.render_gl` (the GL plumbing) are the only ones that import pyrender
and OpenGL (``import oslecs`` does not); EGL is selected (``PYOPENGL_PLATFORM=egl`` unless already
set): Mesa's llvmpipe on machines without a GPU, the GPU where there is one.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .camera import DEFAULT_LIGHTS, AmbientLight, Camera, DirectionalLight, PointLight
from .culling import frustum_planes, in_view
from .errors import ApiError
from .limits import MAX_SIDE
from .impostors import (AZIMUTHS, ELEVATIONS, IMPOSTOR, PHASES, TILE, Atlas, crops, dominant_layers, frame_bounds,
                        quads)
from .model import Model
from .render_gl import (ContactBatch, FixedCamera, GLRenderer, ImpostorBatch, ModelBatch, RenderFlags, capacity,
                        decode_texture, make_platform, pyrender, release_platform)

if TYPE_CHECKING:
    from .world import World

__all__ = ["Renderer", "Camera", "DirectionalLight", "PointLight", "AmbientLight", "DEFAULT_LIGHTS", "build_atlas"]

_BLOB_ALPHA = 0.55  # darkness of a contact shadow at its centre
_SHADOWS = ("contact", "none", "directional")


def _contacts(world, model, palette) -> tuple:
    """Per character: ground centre ``(n, 2)``, disc radius ``(n,)``, darkness ``(n,)``, height ``(n,)``.

    From the world positions of the joints that deform the mesh: the footprint is the spread of
    the lowest quarter of them, the disc fades as the lowest joint lifts off the ground.
    """
    joints = world.joint_world_matrices(model)[:, :, :3, 3][:, palette].astype(np.float64)
    y = joints[:, :, 1]
    lo, hi = y.min(axis=1), y.max(axis=1)
    height = np.maximum(hi - lo, 1e-6)
    low = y <= (lo + 0.25 * height)[:, None]
    x, z = joints[:, :, 0], joints[:, :, 2]
    xmin, xmax = np.where(low, x, np.inf).min(axis=1), np.where(low, x, -np.inf).max(axis=1)
    zmin, zmax = np.where(low, z, np.inf).min(axis=1), np.where(low, z, -np.inf).max(axis=1)
    centre = np.stack([(xmin + xmax) / 2, (zmin + zmax) / 2], axis=1)
    radius = 0.5 * np.maximum(xmax - xmin, zmax - zmin) + 0.18 * height
    lift = np.maximum(lo, 0.0) - 0.1 * height
    alpha = _BLOB_ALPHA * np.clip(1.0 - np.maximum(lift, 0.0) / (0.5 * height), 0.0, 1.0)
    return centre, radius, alpha, height, joints


def _palette(model) -> np.ndarray:
    """The joints that deform ``model``'s mesh (where its contact shadow is)."""
    return np.unique(model.mesh.palette_joints) if model.mesh is not None else np.zeros(0, np.int32)


def _light_pose(direction) -> np.ndarray:
    z = -np.asarray(direction, np.float64)
    z /= np.linalg.norm(z)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(z, x), z
    return pose


def _unit(value, name, *, lo=0.0, hi=1.0, size=3) -> tuple:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (size,) or not np.all(np.isfinite(v)) or np.any(v < lo) or np.any(v > hi):
        raise ApiError(f"{name}: expected {size} numbers in [{lo}, {hi}], got {value!r}")
    return tuple(float(x) for x in v)


class Renderer:
    """Render every character of a :class:`oslecs.World` into ``(height, width, 3) uint8`` frames.

    >>> with Renderer(640, 360) as r:                                        # doctest: +SKIP
    ...     frame = r.render(world, Camera((0, 2, 8), (0, 1, 0)))

    Parameters
    ----------
    width, height : int
        Frame size in pixels.
    background : 3 floats in [0, 1]
        Clear colour (sRGB).
    msaa : int
        Multisample count (0: off; pyrender's default 4x made llvmpipe frames 2-3x slower).
    ground : bool
        Draw a ground plane at y = 0 (world up is +Y).
    ground_color : 3 floats in [0, 1]
    ground_size : float or None
        Side of the square ground centred at the origin; None sizes and centres it from the
        crowd (quantised, so it stays put while the crowd moves).
    shadows : "contact", "none" or "directional"
        "contact": a soft dark disc under each character (cheap, streamed with the crowd);
        "directional": pyrender's shadow map from the first directional light (a second pass
        over every vertex).
    culling : bool
        Draw only the characters the camera may see (:mod:`oslecs.culling`: conservative
        bounding spheres, so the frame is the same); ignored with directional shadows.

    Attributes
    ----------
    last_timings : dict
        Of the last :meth:`render`, in milliseconds: ``upload_ms`` (vertex/colour/shadow
        uploads and buffer rebuilds), ``draw_ms`` (GL drawing until finished), ``readback_ms``
        (pixels to numpy), ``total_ms``; ``rebuilt``, the number of models whose buffers
        were (re)created; ``culled``, the characters not drawn.
    """

    def __init__(self, width: int, height: int, *, background=(0.72, 0.80, 0.88), msaa: int = 0, ground: bool = True,
                 ground_color=(0.50, 0.49, 0.46), ground_size=None, shadows: str = "contact",
                 culling: bool = False):
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= MAX_SIDE:
                raise ApiError(f"{name}: expected a whole number of pixels in 1..{MAX_SIDE}, got {v!r}")
        if isinstance(msaa, bool) or not isinstance(msaa, (int, np.integer)) or msaa not in (0, 2, 4, 8, 16):
            raise ApiError(f"msaa: expected 0 (off), 2, 4, 8 or 16 samples, got {msaa!r}")
        if shadows not in _SHADOWS:
            raise ApiError(f"shadows: expected one of {', '.join(map(repr, _SHADOWS))}, got {shadows!r}")
        if ground_size is not None and not (np.isfinite(ground_size) and ground_size > 0):
            raise ApiError(f"ground_size: expected a positive length or None, got {ground_size!r}")
        self.width, self.height = int(width), int(height)
        self.shadows = shadows
        #: Draw only the characters the camera may see (oslecs.culling; the same pixels). Off with
        #: directional shadows: a character out of view may cast one into it.
        self.culling = bool(culling) and shadows != "directional"
        self._ground_size = None if ground_size is None else float(ground_size)
        self._platform = None
        self._gl = None
        self._batches = {}  # (id(model), mesh level) -> ModelBatch
        self._materials = {}  # (id(material), textured) -> (material, pyrender material)
        self._textures = {}  # id(texture) -> (texture, pyrender.Texture or None)
        self._tints = {}  # id(model) -> (model, sorted entity ids (k,) int64, rgb (k, 3) float32)
        self._atlases = {}  # (id(model), clip, lights) -> (model, oslecs.impostors.Atlas)
        self._impostor_batches = {}  # the same keys -> ImpostorBatch
        self._contact = None
        self._lights = None
        self._light_nodes = []
        self.last_timings = {}
        self._platform = make_platform(self.width, self.height)
        self._gl = GLRenderer(self.width, self.height, int(msaa))
        self._scene = pyrender.Scene(bg_color=(*_unit(background, "background"), 1.0), ambient_light=(0.0, 0.0, 0.0))
        self._camera = FixedCamera(yfov=1.0)
        self._camera_node = self._scene.add(self._camera)
        self._ground_node = None
        if ground:
            quad = pyrender.Primitive(
                positions=np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], np.float32),
                normals=np.tile(np.array([0, 1, 0], np.float32), (4, 1)), indices=np.array([[0, 2, 1], [0, 3, 2]]),
                material=pyrender.MetallicRoughnessMaterial(
                    baseColorFactor=(*_unit(ground_color, "ground_color"), 1.0), metallicFactor=0.0,
                    roughnessFactor=1.0, doubleSided=True))
            self._ground_color = np.asarray(_unit(ground_color, "ground_color"))
            self._ground = quad
            self._ground_node = self._scene.add(pyrender.Mesh([quad]))

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        """Free every GL resource and the context (idempotent)."""
        if self._platform is None:
            return
        try:
            self._platform.make_current()
            for batch in self._batches.values():
                batch.release()
            for batch in self._impostor_batches.values():
                batch.release()
            if self._contact is not None:
                self._contact.release()
            self._gl.delete()
        finally:
            self._batches, self._contact, self._gl, self._impostor_batches = {}, None, None, {}
            platform, self._platform = self._platform, None
            release_platform(platform)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # -- tints -------------------------------------------------------------------------------
    def set_tint(self, model: Model, entity_ids: ArrayLike, rgb: ArrayLike) -> None:
        """Multiply the colour of characters ``entity_ids`` of ``model`` by ``rgb (n, 3)`` (or one (3,)).

        Tints follow entity ids (rows move when characters are despawned); 1 is no tint. Only
        the colour rows that change are re-uploaded at the next :meth:`render`.
        """
        if not isinstance(model, Model):
            raise ApiError(f"set_tint: expected an oslecs.Model, got {type(model).__name__}")
        ids = np.asarray(entity_ids)
        if ids.dtype.kind not in "iu":
            raise ApiError(f"set_tint: entity ids must be integers, got dtype {ids.dtype}")
        ids = ids.astype(np.int64).reshape(-1)
        values = np.asarray(rgb, dtype=np.float64)
        if values.shape == (3,):
            values = np.broadcast_to(values, (len(ids), 3))
        if values.shape != (len(ids), 3) or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ApiError(f"set_tint: expected rgb of shape (3,) or ({len(ids)}, 3), finite and >= 0, "
                           f"got shape {np.shape(rgb)}")
        _, keys, old = self._tints.get(id(model), (model, np.zeros(0, np.int64), np.zeros((0, 3), np.float32)))
        keys, first = np.unique(np.concatenate([ids[::-1], keys]), return_index=True)  # the newest value wins
        vals = np.concatenate([values[::-1].astype(np.float32), old])[first]
        self._tints[id(model)] = (model, keys, vals)

    def clear_tint(self, model: Model | None = None) -> None:
        """Remove the tints of ``model`` (of every model when None)."""
        if model is None:
            self._tints.clear()
        else:
            self._tints.pop(id(model), None)

    def _row_tints(self, model: Model, ids: np.ndarray) -> np.ndarray:
        out = np.ones((len(ids), 3), np.float32)
        entry = self._tints.get(id(model))
        if entry is not None and len(entry[1]):
            _, keys, vals = entry
            pos = np.minimum(np.searchsorted(keys, ids), len(keys) - 1)
            hit = keys[pos] == ids
            out[hit] = vals[pos[hit]]
        return out

    # -- materials ---------------------------------------------------------------------------
    def _texture(self, texture):
        entry = self._textures.get(id(texture))
        if entry is None:
            entry = (texture, decode_texture(texture))
            self._textures[id(texture)] = entry
        return entry[1]

    def _material(self, material, textured: bool):
        key = (id(material), textured)
        entry = self._materials.get(key)
        if entry is None:
            base = (1.0, 1.0, 1.0, 1.0) if material is None else tuple(float(c) for c in material.base_color)
            tex = self._texture(material.texture) if textured else None
            pm = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=(*base[:3], 1.0), baseColorTexture=tex, metallicFactor=0.0, roughnessFactor=0.7,
                alphaMode="OPAQUE", doubleSided=bool(material is not None and material.double_sided))
            entry = (material, pm)
            self._materials[key] = entry
        return entry[1]

    # -- rendering ---------------------------------------------------------------------------
    def invalidate(self) -> None:
        """Drop every model's GL buffers, so the next :meth:`render` rebuilds them (for measurements)."""
        if self._platform is None:
            return
        self._platform.make_current()
        for batch in self._batches.values():
            self._scene.remove_node(batch.node)
            batch.release()
        self._batches = {}

    def render(self, world: World, camera: Camera, lights: list | None = None, *,
               characters: bool = True) -> np.ndarray:
        """The frame of ``world`` seen by ``camera``: ``(height, width, 3) uint8``, row 0 at the top.

        ``lights``: a sequence of :class:`DirectionalLight`, :class:`PointLight` and
        :class:`AmbientLight` (at most 4 of each kind); None is :data:`DEFAULT_LIGHTS`.
        The same world state gives the same frame, bit for bit, on the same machine.
        ``characters=False``: the frame without the characters and their shadows (the ground
        placed as with them), e.g. to find their silhouettes.
        """
        if self._platform is None:
            raise ApiError("render: this Renderer has been closed")
        if not isinstance(camera, Camera):
            raise ApiError(f"render: expected an oslecs.camera.Camera, got {type(camera).__name__}")
        t0 = time.perf_counter()
        self._platform.make_current()
        self._set_lights(lights)
        self._camera.matrix = camera.projection_matrix(self.width / self.height)
        self._camera.znear, self._camera.zfar = float(camera.znear), float(camera.zfar)
        self._scene.set_pose(self._camera_node, np.linalg.inv(camera.view_matrix()))
        rebuilt = culled = 0
        planes = frustum_planes(camera, self.width / self.height) if self.culling else None
        impostors = []  # (model, rows drawn as impostors)
        live = set()
        feet, bounds, heights = [], [], []
        want_feet = self.shadows != "none" or (self._ground_node is not None and self._ground_size is None)
        for model in world.models:
            n = world.count(model)
            rows = None
            if self.culling and n:
                seen = in_view(world, model, camera, self.width / self.height, planes=planes)
                if not seen.all():
                    rows = np.flatnonzero(seen)
                    culled += n - len(rows)
            parts = [rows]  # the rows drawn at each mesh level (None: every row)
            level = world.mesh_levels(model) if n else np.zeros(0, np.int8)
            if level.any():
                drawn = np.arange(n) if rows is None else rows
                at = level[drawn]
                parts = [drawn[at == k] for k in range(len(model.levels) + 1)]
                far = drawn[at == IMPOSTOR]
                if len(far):
                    impostors.append((model, far))
            else:  # the other levels' batches are kept, hidden
                parts += [np.zeros(0, np.int64)] * len(model.levels)
            tints = self._row_tints(model, world.ids(model)) if n else None
            followers, leaders = world.instanced(model) if n else (None, None)
            sharing = followers is not None and len(followers) > 0
            drew = []
            for k, part in enumerate(parts):
                key = (id(model), k)
                batch = self._batches.get(key)
                if batch is not None and (batch.model is not model or batch.instancing != sharing):
                    self._drop(key)
                    batch = None
                m = n if part is None else len(part)
                if m == 0 and batch is None:
                    continue
                if batch is None or m > batch.capacity:
                    if batch is not None:
                        self._drop(key)
                    batch = ModelBatch(model, capacity(m), self._material, level=k, instancing=sharing)
                    if batch.mesh is not None:
                        batch.node = self._scene.add(batch.mesh)
                    self._batches[key] = batch
                    rebuilt += 1
                live.add(key)
                if sharing and m:
                    part = self._stream_shared(world, model, batch, np.arange(n) if part is None else part,
                                               followers, leaders, tints)
                else:
                    batch.stream(world, part)
                if m:
                    batch.update_colors(tints if part is None else tints[part])
                drew.append(batch)
            palette = _palette(model)
            if n and want_feet and len(palette):
                centre, radius, alpha, height, joints = _contacts(world, model, palette)
                feet.append((centre, radius, alpha))
                heights.append(float(np.median(height)))
                lo, hi = joints.min(axis=(0, 1)), joints.max(axis=(0, 1))
                pad = 0.3 * float(height.max())
                bounds.append((lo - pad, hi + pad))
                for batch in drew:
                    batch.set_bounds(lo - pad, hi + pad)
        for key in set(self._batches) - live:
            self._drop(key)
        drawn_far = self._stream_impostors(world, camera, lights, impostors if characters else [])
        self._place_ground(bounds, heights)
        self._stream_contacts(feet if characters else [])
        if not characters:
            for batch in self._batches.values():
                if batch.mesh is not None:
                    batch.mesh.is_visible = False
        flags = RenderFlags.OFFSCREEN
        if self.shadows == "directional":
            flags |= RenderFlags.SHADOWS_DIRECTIONAL
        t1 = time.perf_counter()
        frame = self._gl.render(self._scene, flags)
        t2 = time.perf_counter()
        self.last_timings = {"upload_ms": 1e3 * (t1 - t0), "draw_ms": 1e3 * (self._gl.draw_done - t1),
                             "readback_ms": 1e3 * (t2 - self._gl.draw_done), "total_ms": 1e3 * (t2 - t0),
                             "rebuilt": rebuilt, "culled": culled, "impostors": drawn_far}
        return frame

    def _stream_shared(self, world, model, batch, rows, followers, leaders, tints) -> np.ndarray:
        """Stream the drawn ``rows`` of a batch whose crowd has characters drawn from another's mesh
        (:meth:`oslecs.World.set_instanced_sharing`): those whose leader is drawn in the batch with
        the same tint are instances of the leader's slot, moved by ``P_f @ inv(P_l)``; the others
        get the leader's mesh so moved into a slot of their own. Returns the rows given slots."""
        lead = np.full(world.count(model), -1, np.int64)
        lead[followers] = leaders
        of = lead[rows]
        drawn = np.zeros(world.count(model), bool)
        drawn[rows] = True
        inst = (of >= 0) & drawn[np.maximum(of, 0)]
        inst &= np.all(tints[rows] == tints[np.maximum(of, 0)], axis=1)
        slots = rows[~inst]
        place = world.placements(model).astype(np.float64)
        verts = np.array(world.level_vertices(model, batch.level)[slots])
        nrms = np.array(world.level_normals(model, batch.level)[slots])
        copy = np.flatnonzero(lead[slots] >= 0)  # followers drawn from a copy of their leader's mesh
        if len(copy):
            src = lead[slots[copy]]
            rel = place[slots[copy]] @ np.linalg.inv(place[src])
            v = np.asarray(world.level_vertices(model, batch.level)[src], np.float64)
            verts[copy] = np.einsum("kij,kvj->kvi", rel[:, :3, :3], v) + rel[:, None, :3, 3]
            nv = np.einsum("kij,kvj->kvi", rel[:, :3, :3], np.asarray(world.level_normals(model, batch.level)[src]))
            nrms[copy] = nv / np.maximum(np.linalg.norm(nv, axis=2, keepdims=True), 1e-12)
        batch.stream_arrays(verts, nrms)
        f = rows[inst]
        slot_of = np.full(world.count(model), -1, np.int64)
        slot_of[slots] = np.arange(len(slots))
        at = slot_of[lead[f]]
        order = np.argsort(at, kind="stable")
        rel = place[f[order]] @ np.linalg.inv(place[lead[f[order]]])
        batch.set_instances(at[order], rel)
        return slots

    def _stream_impostors(self, world, camera, lights, impostors) -> int:
        """Stream the quads of the characters drawn as impostors (one batch per model and clip,
        atlases made on first use); returns how many."""
        view = camera.view_matrix()
        self._gl.view_projection = (camera.projection_matrix(self.width / self.height) @ view).astype(np.float32)
        used, total = [], 0
        for model, rows in impostors:
            table = world.table(model)
            clip, phase = dominant_layers(table, world.count(model))
            clip, phase = clip[rows], phase[rows]
            place = world.placements(model)[rows]
            tints = self._row_tints(model, world.ids(model)[rows])
            for c in np.unique(clip):
                if c < 0:
                    continue
                key = (id(model), int(c), self._lights)
                atlas = self._atlases.get(key)
                if atlas is None or atlas[0] is not model:
                    atlas = (model, build_atlas(model, table.runtime.clip_names[c], self._lights))
                    self._atlases[key] = atlas
                    self._platform.make_current()  # the atlas was drawn in a context of its own
                sel = clip == c
                m = int(sel.sum())
                batch = self._impostor_batches.get(key)
                if batch is None or batch.atlas is not atlas[1] or m > batch.capacity:
                    if batch is not None:
                        batch.release()
                    batch = ImpostorBatch(atlas[1], capacity(m))
                    self._impostor_batches[key] = batch
                corners, uv = quads(atlas[1], place[sel], phase[sel], view)
                batch.stream(corners, uv, tints[sel])
                used.append(batch)
                total += m
        for batch in self._impostor_batches.values():
            if all(batch is not b for b in used):
                batch.count = 0
        self._gl.impostors = used
        return total

    def _drop(self, key) -> None:
        batch = self._batches.pop(key)
        if batch.node is not None:
            self._scene.remove_node(batch.node)
        batch.release()

    def _set_lights(self, lights) -> None:
        lights = DEFAULT_LIGHTS if lights is None else tuple(lights)
        if lights == self._lights:
            return
        kinds = (DirectionalLight, PointLight, AmbientLight)
        for light in lights:
            if not isinstance(light, kinds):
                raise ApiError(f"lights: expected DirectionalLight, PointLight or AmbientLight, got {light!r}")
        for kind in kinds[:2]:
            if sum(isinstance(light, kind) for light in lights) > 4:
                raise ApiError(f"lights: at most 4 of kind {kind.__name__}")
        for node in self._light_nodes:
            self._scene.remove_node(node)
        self._light_nodes = []
        ambient = np.zeros(3)
        for light in lights:
            if isinstance(light, AmbientLight):
                ambient += np.asarray(light.color) * float(light.intensity)
            elif isinstance(light, DirectionalLight):
                node = self._scene.add(pyrender.DirectionalLight(color=light.color, intensity=float(light.intensity)),
                                       pose=_light_pose(light.direction))
                self._light_nodes.append(node)
            else:
                pose = np.eye(4)
                pose[:3, 3] = light.position
                node = self._scene.add(pyrender.PointLight(color=light.color, intensity=float(light.intensity)),
                                       pose=pose)
                self._light_nodes.append(node)
        self._scene.ambient_light = ambient
        self._lights = lights
        if self._ground_node is not None:
            self._light_ground(lights, ambient)

    def _light_ground(self, lights, ambient) -> None:
        """Draw the ground unlit with its Lambert + ambient colour unless point lights or shadow maps
        make its shading vary: the full PBR shader on a plane filling half the frame costs llvmpipe
        tens of milliseconds."""
        ground = self._ground
        ground.flat = self.shadows != "directional" and not any(isinstance(x, PointLight) for x in lights)
        if not ground.flat:
            ground.material.baseColorFactor = (*self._ground_color, 1.0)
            return
        linear = self._ground_color * ambient
        for light in lights:
            if isinstance(light, DirectionalLight):
                d = np.asarray(light.direction) / np.linalg.norm(light.direction)
                nl = max(-d[1], 0.001)
                linear = linear + self._ground_color * 0.96 * 0.96 / np.pi * nl * float(light.intensity) * np.asarray(
                    light.color)
        ground.material.baseColorFactor = (*np.clip(linear, 0, 1) ** (1 / 2.2), 1.0)

    def _place_ground(self, bounds, heights) -> None:
        if self._ground_node is None:
            return
        if self._ground_size is not None:
            half, cx, cz = self._ground_size / 2, 0.0, 0.0
        else:
            h = max(heights) if heights else 1.0
            if bounds:
                lo = np.min([b[0] for b in bounds], axis=0)
                hi = np.max([b[1] for b in bounds], axis=0)
                ext = 0.5 * max(hi[0] - lo[0], hi[2] - lo[2])
                cx, cz = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[2] + hi[2])
            else:
                ext, cx, cz = 0.0, 0.0, 0.0
            # Powers of two and a coarse grid: the ground stays put while the crowd moves about.
            half = 2.0 ** np.ceil(np.log2(ext + 30.0 * h))
            step = half / 8
            cx, cz = step * np.round(cx / step), step * np.round(cz / step)
        pose = np.diag([half, 1.0, half, 1.0])
        pose[0, 3], pose[2, 3] = cx, cz
        self._scene.set_pose(self._ground_node, pose)

    def _stream_contacts(self, feet) -> None:
        if self.shadows != "contact" or self._ground_node is None:
            if self._contact is not None:
                self._contact.mesh.is_visible = False
            return
        m = sum(len(f[0]) for f in feet)
        if self._contact is None or m > self._contact.capacity:
            if self._contact is not None:
                self._scene.remove_node(self._contact.node)
                self._contact.release()
            self._contact = ContactBatch(capacity(m))
            self._contact.node = self._scene.add(self._contact.mesh)
        if m:
            centre, radius, alpha = (np.concatenate(parts) for parts in zip(*feet))
        else:
            centre, radius, alpha = np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        self._contact.stream(centre, radius, alpha)


def build_atlas(model, clip: str, lights=None, *, tile: int = TILE) -> Atlas:
    """The sprites of ``model`` playing ``clip`` under ``lights`` (None: the default lights).

    Drawn three frames per elevation: a grid of AZIMUTHS x PHASES copies of the character, each
    turned and posed for its sprite, seen from far away through a narrow field of view (so nearly
    orthographic that every tile frames its copy the same way), by a camera on the +Z side."""
    from .world import World

    c0, half = frame_bounds(model, clip)
    dur = max(model.clips[clip].duration, 1e-6)
    cols, rows = AZIMUTHS, PHASES
    side = 2.0 * half  # a tile, in model units
    reach = side * max(cols, rows)
    distance = 60.0 * reach
    fov = math.degrees(2.0 * math.atan(0.5 * rows * side / distance))
    base = np.zeros((len(ELEVATIONS) * rows * tile, cols * tile, 4), np.uint8)
    fixed = np.zeros_like(base)
    world = World()
    n = cols * rows
    az = 2.0 * np.pi * (np.arange(n) % cols) / cols  # the camera's direction in the copy's own frame
    times = (np.arange(n) // cols + 0.5) / rows * dur
    ids = world.spawn(model, n, clip=clip, time=times, speed=0.0)
    turn = np.tile(np.eye(4), (n, 1, 1))  # about +Y by -az: the camera (on +Z) is then at az in the copy's frame
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 2, 0], turn[:, 2, 2] = np.cos(az), -np.sin(az), np.sin(az), np.cos(az)
    col = np.arange(n) % cols - (cols - 1) / 2
    row = np.arange(n) // cols - (rows - 1) / 2
    table = world.table(model)
    with Renderer(cols * tile, rows * tile, ground=False, shadows="none", background=(0.0, 0.0, 0.0)) as r:
        for e, elev in enumerate(ELEVATIONS):
            el = math.radians(elev)
            d = np.array([0.0, math.sin(el), math.cos(el)])  # toward the camera
            right = np.array([1.0, 0.0, 0.0])
            up = np.cross(d, right)
            grid = col[:, None] * side * right + (-row)[:, None] * side * up  # row 0 at the top
            place = turn.copy()
            place[:, :3, 3] = grid - np.einsum("nij,j->ni", turn[:, :3, :3], c0)
            table.columns["placement"][:n] = place
            world.step(0.0)
            cam = Camera(position=tuple(distance * d), target=(0.0, 0.0, 0.0), yfov_deg=fov,
                         znear=distance - reach, zfar=distance + reach)
            r.clear_tint()
            r._scene.bg_color = np.array([0.0, 0.0, 0.0, 1.0])
            black = r.render(world, cam, lights).astype(np.int16)
            r._scene.bg_color = np.array([1.0, 1.0, 1.0, 1.0])
            white = r.render(world, cam, lights).astype(np.int16)
            r.set_tint(model, ids, (0.0, 0.0, 0.0))
            r._scene.bg_color = np.array([0.0, 0.0, 0.0, 1.0])
            untinted = r.render(world, cam, lights)
            alpha = np.clip(255 - (white - black).max(axis=2), 0, 255).astype(np.uint8)
            block = slice(e * rows * tile, (e + 1) * rows * tile)
            base[block, :, :3] = np.minimum(black, alpha[..., None])
            base[block, :, 3] = alpha
            fixed[block, :, :3] = np.minimum(untinted, alpha[..., None])
            fixed[block, :, 3] = alpha
    return Atlas(base, fixed, c0, half, cols, tile, crops(base[..., 3], tile))

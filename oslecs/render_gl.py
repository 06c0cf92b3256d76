"""GL plumbing of :mod:`oslecs.render`: pyrender renderer, shared-buffer primitives and batches (EGL).

Importing this module selects EGL (``PYOPENGL_PLATFORM=egl`` unless already set) before
OpenGL or pyrender is imported; with :mod:`oslecs.render` it is the only module that uses GL.
"""

from __future__ import annotations

import ctypes
import logging
import os
import time
import warnings

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

if "infty" not in np.__dict__:  # numpy 2 removed np.infty; pyrender still uses it (bounds, shadows)
    np.infty = np.inf

import OpenGL.contextdata  # noqa: E402
import pyrender  # noqa: E402
from OpenGL import GL  # noqa: E402
from pyrender.constants import BufFlags, RenderFlags  # noqa: E402
from pyrender.shader_program import ShaderProgram, ShaderProgramCache  # noqa: E402

from .errors import ApiError, FormatWarning  # noqa: E402
from .model import Model  # noqa: E402

_log = logging.getLogger(__name__)

_F32 = 4
RIM = 24  # vertices on the rim of a contact-shadow disc

# --------------------------------------------------------------------------------------------
# pyrender pieces: shaders, framebuffer, a primitive drawing from shared buffers
# --------------------------------------------------------------------------------------------
# Vertex work dominates on llvmpipe: pyrender's vertex shaders multiply four 4x4 matrices and
# invert one per vertex. Every model matrix drawn here is a rotation times a scale that keeps
# normals' directions (identity for the crowds), so the normal matrix can be M itself and the
# products can be matrix-vector ones. (old, new) pairs; a missing one is harmlessly skipped.
_SHADER_EDITS = (
    ("gl_Position = P * V * M * inst_m * vec4(position, 1);\n    frag_position = vec3(M * inst_m * vec4(position, 1.0));",
     "vec4 world_position = M * (inst_m * vec4(position, 1.0));\n    gl_Position = P * (V * world_position);\n"
     "    frag_position = vec3(world_position);"),
    ("mat4 N = transpose(inverse(M * inst_m));", "mat4 N = M * inst_m;"),
    ("frag_normal = normalize(vec3(N * vec4(normal, 0.0)));",
     "frag_normal = normalize(vec3(M * (inst_m * vec4(normal, 0.0))));"),
    ("gl_Position = light_matrix * M * inst_m * vec4(position, 1.0);",
     "gl_Position = light_matrix * (M * (inst_m * vec4(position, 1.0)));"),
)


class _Program(ShaderProgram):
    """pyrender's shaders with :data:`_SHADER_EDITS` applied."""

    def _load(self, shader_filename):
        text = super()._load(shader_filename)
        for old, new in _SHADER_EDITS:
            text = text.replace(old, new)
        return text


class _ProgramCache(ShaderProgramCache):
    def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        defines = dict(defines or {})
        key = (OpenGL.contextdata.getContext(), vertex_shader, fragment_shader, geometry_shader,
               tuple(sorted(defines.items())))
        program = self._program_cache.get(key)
        if program is None:
            def path(name):
                return None if name is None else os.path.join(self.shader_dir, name)
            program = _Program(path(vertex_shader), path(fragment_shader), path(geometry_shader), defines)
            self._program_cache[key] = program
        return program


class GLRenderer(pyrender.Renderer):
    """pyrender's renderer with a configurable MSAA sample count (pyrender hardcodes 4), colour-only
    readback, a draw/readback time split, and contact shadows drawn without depth writes."""

    def __init__(self, width, height, samples):
        super().__init__(width, height)
        self._samples = int(samples)
        self._program_cache = _ProgramCache()
        self.draw_done = 0.0
        self.impostors = []  # ImpostorBatch, drawn after the scene's meshes
        self.view_projection = np.eye(4, dtype=np.float32)

    def _configure_main_framebuffer(self):
        if self._main_fb is not None and self._main_fb_dims == (self.viewport_width, self.viewport_height):
            return
        self._delete_main_framebuffer()
        w, h = self.viewport_width, self.viewport_height

        def framebuffer(samples):
            cb, db = GL.glGenRenderbuffers(2)
            for rb, fmt in ((cb, GL.GL_RGBA8), (db, GL.GL_DEPTH_COMPONENT24)):
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
                if samples:
                    GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt, w, h)
                else:
                    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, w, h)
            fb = GL.glGenFramebuffers(1)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, cb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, db)
            return fb, cb, db

        self._main_fb, self._main_cb, self._main_db = framebuffer(0)
        if self._samples:
            self._main_fb_ms, self._main_cb_ms, self._main_db_ms = framebuffer(self._samples)
        else:  # draw straight into the single-sample framebuffer
            self._main_fb_ms, self._main_cb_ms, self._main_db_ms = self._main_fb, None, None
        self._main_fb_dims = (w, h)

    def _delete_main_framebuffer(self):
        for fb in {self._main_fb, self._main_fb_ms} - {None}:
            GL.glDeleteFramebuffers(1, [fb])
        for rb in (self._main_cb, self._main_db, self._main_cb_ms, self._main_db_ms):
            if rb is not None:
                GL.glDeleteRenderbuffers(1, [rb])
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)

    def _read_main_framebuffer(self, scene, flags):
        w, h = self._main_fb_dims
        for batch in self.impostors:  # after every mesh, into the same framebuffer and depth
            batch.draw(self.view_projection)
        GL.glFinish()
        self.draw_done = time.perf_counter()
        if self._samples:
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        data = GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1].copy()

    def _get_primitive_program(self, primitive, flags, program_flags):
        if getattr(primitive, "flat", False):  # unlit: its colour is computed on the CPU (ground, shadows)
            flags |= RenderFlags.FLAT
        return super()._get_primitive_program(primitive, flags, program_flags)

    def _bind_and_draw_primitive(self, primitive, pose, program, flags):
        if isinstance(primitive, InstancedPrimitive):
            primitive.upload()
            if not primitive.groups:
                return None
            super()._bind_and_draw_primitive(primitive, pose, program, flags)  # material, lights; draws nothing
            GL.glBindVertexArray(primitive._vaid)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, primitive._inst)
            loc = len(primitive._attributes)
            count = primitive._index_data.size
            for base, first, n in primitive.groups:
                for i in range(4):
                    GL.glVertexAttribPointer(loc + i, 4, GL.GL_FLOAT, GL.GL_FALSE, 16 * _F32,
                                             ctypes.c_void_p(16 * _F32 * first + 4 * _F32 * i))
                GL.glDrawElementsInstancedBaseVertex(GL.GL_TRIANGLES, count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0),
                                                     n, base)
            GL.glBindVertexArray(0)
            return None
        if not getattr(primitive, "overlay", False):
            return super()._bind_and_draw_primitive(primitive, pose, program, flags)
        # Contact shadows lie on the ground: pull them in front of it and let them overlap.
        GL.glDepthMask(GL.GL_FALSE)
        GL.glEnable(GL.GL_POLYGON_OFFSET_FILL)
        GL.glPolygonOffset(-1.0, -4.0)
        try:
            super()._bind_and_draw_primitive(primitive, pose, program, flags)
        finally:
            GL.glDisable(GL.GL_POLYGON_OFFSET_FILL)
            GL.glDepthMask(GL.GL_TRUE)


class SharedPrimitive(pyrender.Primitive):
    """A primitive whose attributes are buffers owned by a batch; only its index buffer is its own.

    ``indices`` is the drawn prefix of ``index_data`` (the first characters' triangles), so a
    crowd that shrinks or grows within capacity is drawn without touching any buffer.
    """

    def __init__(self, attributes, flags, index_data, material, *, overlay=False):
        super().__init__(positions=np.zeros((2, 3), np.float32), material=material)
        self._attributes = attributes  # [(vbo, components)] in pyrender's location order
        self._flags = flags
        self._index_data = np.ascontiguousarray(index_data, dtype=np.uint32)
        self._indices = self._index_data[:0]
        self._ebo = None
        self.overlay = overlay
        self.flat = overlay

    def draw_prefix(self, triangles: int) -> None:
        self._indices = self._index_data[:triangles]

    def set_bounds(self, lo, hi) -> None:
        self._positions = np.array([lo, hi], np.float32)
        self._bounds = None

    def _compute_buf_flags(self):
        return self._flags

    def _compute_transparency(self):
        return self.overlay  # overlays are drawn after every solid (pyrender sorts solids first)

    def _add_to_context(self):
        if self._vaid is not None:
            raise ValueError("primitive is already bound to a context")
        self._vaid = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(self._vaid)
        loc = 0
        for vbo, size in self._attributes:
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
            GL.glVertexAttribPointer(loc, size, GL.GL_FLOAT, GL.GL_FALSE, size * _F32, ctypes.c_void_p(0))
            GL.glEnableVertexAttribArray(loc)
            loc += 1
        inst = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, inst)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, 16 * _F32, np.eye(4, dtype=np.float32), GL.GL_STATIC_DRAW)
        for i in range(4):
            GL.glEnableVertexAttribArray(loc + i)
            GL.glVertexAttribPointer(loc + i, 4, GL.GL_FLOAT, GL.GL_FALSE, 16 * _F32, ctypes.c_void_p(4 * _F32 * i))
            GL.glVertexAttribDivisor(loc + i, 1)
        self._ebo = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self._ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, self._index_data.nbytes, self._index_data, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        self._buffers = [inst, self._ebo]  # the shared attribute buffers belong to the batch

    def _remove_from_context(self):
        if self._vaid is not None:
            GL.glDeleteVertexArrays(1, [self._vaid])
            GL.glDeleteBuffers(len(self._buffers), self._buffers)
            self._vaid, self._ebo, self._buffers = None, None, []


class InstancedPrimitive(SharedPrimitive):
    """One character slot's triangles of a batch, drawn once per instance with its own matrix
    (pyrender's ``inst_m``): for each group of instances of one slot, a draw offset to the slot's
    vertices (:meth:`GLRenderer._bind_and_draw_primitive`)."""

    def __init__(self, attributes, flags, index_data, material, capacity):
        super().__init__(attributes, flags, index_data, material)
        self.capacity = capacity
        self.groups = []  # (base vertex, first instance, instances)
        self._inst = None

    def _add_to_context(self):
        super()._add_to_context()
        self._inst = self._buffers[0]  # the per-instance matrices, sized for every slot
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._inst)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, self.capacity * 16 * _F32, None, GL.GL_DYNAMIC_DRAW)

    def set_instances(self, slots, matrices, vertices_per_slot) -> None:
        self.draw_prefix(0)  # pyrender's own draw call draws nothing: the groups are drawn after it
        self._pending = (np.asarray(slots, np.int64), np.asarray(matrices, np.float32), int(vertices_per_slot))
        self.groups = [] if not len(slots) else [None]

    def upload(self) -> None:
        """Stream the matrices (at draw time: the buffer exists once the primitive is in the context)."""
        slots, matrices, per = self._pending
        self.groups = []
        if not len(slots):
            return
        _write(self._inst, np.ascontiguousarray(np.transpose(matrices, (0, 2, 1))))  # column-major, as pyrender
        starts = np.flatnonzero(np.r_[True, slots[1:] != slots[:-1]])
        ends = np.r_[starts[1:], len(slots)]
        self.groups = [(int(slots[a]) * per, int(a), int(b - a)) for a, b in zip(starts, ends)]


def _new_buffer(nbytes: int, data=None):
    vbo = GL.glGenBuffers(1)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
    GL.glBufferData(GL.GL_ARRAY_BUFFER, max(int(nbytes), 4), data, GL.GL_DYNAMIC_DRAW)
    return vbo


def _write(vbo: int, array: np.ndarray, offset_bytes: int = 0) -> None:
    """Copy a C-contiguous array into a buffer (one glBufferSubData, no Python-side copy)."""
    if array.size == 0:
        return
    array = np.ascontiguousarray(array)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
    GL.glBufferSubData(GL.GL_ARRAY_BUFFER, int(offset_bytes), array.nbytes, ctypes.c_void_p(array.ctypes.data))


def capacity(n: int) -> int:
    return 1 << max(3, int(n - 1).bit_length())


# --------------------------------------------------------------------------------------------
# batches
# --------------------------------------------------------------------------------------------
class ModelBatch:
    """The GL buffers and pyrender mesh of one model's crowd (``capacity`` character slots)."""

    def __init__(self, model: Model, capacity: int, materials, level: int = 0, instancing: bool = False):
        mesh = model.mesh if level == 0 else model.levels[level - 1].mesh
        self.model = model
        self.level = level
        self.instancing = instancing
        self.capacity = capacity
        self.num_vertices = v = mesh.num_vertices
        self.palette = np.unique(mesh.palette_joints)
        cap_v = capacity * v
        self.vbo_pos = _new_buffer(cap_v * 3 * _F32)
        self.vbo_nrm = _new_buffer(cap_v * 3 * _F32)
        self.vbo_col = _new_buffer(cap_v * 4 * _F32)
        self.base_color = (np.ones((v, 4), np.float32) if mesh.colors is None
                           else np.ascontiguousarray(mesh.colors, dtype=np.float32))
        self.row_tint = np.full((capacity, 3), np.nan, np.float32)  # tint the colour buffer holds per row
        # 1 where per-character tints apply, 0 on untinted materials (Material.tinted = False)
        self.tint_weight = np.ones((v, 1), np.float32)
        for p in mesh.primitives:
            if p.material is not None and not p.material.tinted:
                self.tint_weight[p.vertex_start:p.vertex_start + p.vertex_count] = 0.0
        attrs = [(self.vbo_pos, 3), (self.vbo_nrm, 3)]
        self.vbo_uv = None
        self.buffers = [self.vbo_pos, self.vbo_nrm, self.vbo_col]
        textured = mesh.uvs is not None and any(p.material is not None and p.material.texture is not None
                                                for p in mesh.primitives)
        if textured:
            uv = np.array(mesh.uvs, np.float32)
            uv[:, 1] = 1.0 - uv[:, 1]  # glTF/MD5 put v=0 at the image's top; pyrender uploads bottom-up
            self.vbo_uv = _new_buffer(cap_v * 2 * _F32, np.ascontiguousarray(np.tile(uv, (capacity, 1))))
            self.buffers.append(self.vbo_uv)
        self.primitives = []
        self.tri_count = []
        offsets = (np.arange(capacity, dtype=np.int64) * v)[:, None, None]
        for p in mesh.primitives:
            if not len(p.triangles) or p.vertex_count == 0:
                continue
            tex = textured and p.material is not None and p.material.texture is not None
            flags = BufFlags.POSITION | BufFlags.NORMAL | BufFlags.COLOR_0
            layout = list(attrs)
            if tex:
                flags |= BufFlags.TEXCOORD_0
                layout.append((self.vbo_uv, 2))
            layout.append((self.vbo_col, 4))
            index = (p.triangles.astype(np.int64)[None] + p.vertex_start + offsets).reshape(-1, 3)
            self.primitives.append(SharedPrimitive(layout, flags, index, materials(p.material, tex)))
            self.tri_count.append(len(p.triangles))
        self.instanced = []  # per material: one slot's triangles drawn once per instance
        if instancing:
            for prim in self.primitives:
                one = prim._index_data[: self.tri_count[len(self.instanced)]]
                self.instanced.append(InstancedPrimitive(prim._attributes, prim._flags, one, prim.material,
                                                         capacity))
        every = self.primitives + self.instanced
        self.mesh = pyrender.Mesh(every, is_visible=bool(every)) if every else None
        self.node = None

    def stream_arrays(self, vertices: np.ndarray, normals: np.ndarray) -> int:
        """Upload ``vertices`` and ``normals (m, V, 3)`` into the first m slots; returns m."""
        n = len(vertices)
        if n:
            _write(self.vbo_pos, vertices)
            _write(self.vbo_nrm, normals)
        for prim, t in zip(self.primitives, self.tri_count):
            prim.draw_prefix(n * t)
        if self.mesh is not None:
            self.mesh.is_visible = n > 0 or any(p.groups for p in self.instanced)
        return n

    def set_instances(self, slots: np.ndarray, matrices: np.ndarray) -> None:
        """Draw slot ``slots[i]``'s mesh again moved by ``matrices[i] (4, 4)`` (slots ascending)."""
        for prim in self.instanced:
            prim.set_instances(slots, matrices, self.num_vertices)
        if self.mesh is not None and len(slots):
            self.mesh.is_visible = True

    def stream(self, world, rows=None) -> int:
        """Upload this frame's posed vertices and normals at the batch's mesh level, of every
        character or of the table rows ``rows`` (ascending: the drawn ones, in their order); returns
        the number drawn."""
        if rows is None:
            n = world.count(self.model)
            if n:
                _write(self.vbo_pos, world.level_vertices(self.model, self.level))
                _write(self.vbo_nrm, world.level_normals(self.model, self.level))
        else:
            n = len(rows)
            if n:
                _write(self.vbo_pos, world.level_vertices(self.model, self.level)[rows])
                _write(self.vbo_nrm, world.level_normals(self.model, self.level)[rows])
        for prim, t in zip(self.primitives, self.tri_count):
            prim.draw_prefix(n * t)
        for prim in self.instanced:
            prim.set_instances(np.zeros(0, np.int64), np.zeros((0, 4, 4)), self.num_vertices)
        if self.mesh is not None:
            self.mesh.is_visible = n > 0
        return n

    def update_colors(self, rows_tint: np.ndarray) -> None:
        """Rewrite the colours of the rows whose tint differs from what the buffer holds."""
        n = len(rows_tint)
        changed = np.flatnonzero(np.any(rows_tint != self.row_tint[:n], axis=1))
        if not len(changed):
            return
        lo, hi = int(changed[0]), int(changed[-1]) + 1
        tint = np.ones((hi - lo, 1, 4), np.float32)
        tint[:, 0, :3] = rows_tint[lo:hi]
        tint = 1.0 + self.tint_weight[None] * (tint - 1.0)  # (rows, V, 4)
        _write(self.vbo_col, self.base_color[None] * tint, lo * self.num_vertices * 4 * _F32)
        self.row_tint[lo:hi] = rows_tint[lo:hi]

    def set_bounds(self, lo, hi) -> None:
        for prim in self.primitives + self.instanced:
            prim.set_bounds(lo, hi)
        if self.mesh is not None:
            self.mesh._bounds = None

    def release(self) -> None:
        GL.glDeleteBuffers(len(self.buffers), self.buffers)
        self.buffers = []


class ContactBatch:
    """Dark translucent discs under every character, streamed each frame like the crowd."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        per = RIM + 1
        self.vbo_pos = _new_buffer(capacity * per * 3 * _F32)
        normals = np.tile(np.array([0.0, 1.0, 0.0], np.float32), (capacity * per, 1))
        self.vbo_nrm = _new_buffer(normals.nbytes, normals)
        self.vbo_col = _new_buffer(capacity * per * 4 * _F32)
        k = np.arange(RIM)
        fan = np.stack([np.zeros(RIM, np.int64), 1 + (k + 1) % RIM, 1 + k], axis=1)  # counter-clockwise seen from +Y
        index = (fan[None] + (np.arange(capacity) * per)[:, None, None]).reshape(-1, 3)
        material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(0.0, 0.0, 0.0, 1.0), metallicFactor=0.0,
                                                      roughnessFactor=1.0, alphaMode="BLEND", doubleSided=True)
        flags = BufFlags.POSITION | BufFlags.NORMAL | BufFlags.COLOR_0
        self.primitive = SharedPrimitive([(self.vbo_pos, 3), (self.vbo_nrm, 3), (self.vbo_col, 4)], flags, index,
                                          material, overlay=True)
        self.mesh = pyrender.Mesh([self.primitive])
        self.node = None
        angle = 2 * np.pi * k / RIM
        self.rim = np.stack([np.cos(angle), np.zeros(RIM), np.sin(angle)], axis=1)

    def stream(self, centre: np.ndarray, radius: np.ndarray, alpha: np.ndarray) -> None:
        """``centre (m, 2)`` ground xz, ``radius (m,)``, ``alpha (m,)`` darkness at the centre."""
        m = len(centre)
        pos = np.zeros((m, RIM + 1, 3), np.float32)
        pos[:, :, 0] = centre[:, None, 0]
        pos[:, :, 2] = centre[:, None, 1]
        pos[:, 1:, :] += radius[:, None, None] * self.rim[None]
        col = np.zeros((m, RIM + 1, 4), np.float32)
        col[:, 0, 3] = alpha
        _write(self.vbo_pos, pos)
        _write(self.vbo_col, col)
        self.primitive.draw_prefix(m * RIM)
        self.mesh.is_visible = m > 0

    def release(self) -> None:
        GL.glDeleteBuffers(3, [self.vbo_pos, self.vbo_nrm, self.vbo_col])


class FixedCamera(pyrender.PerspectiveCamera):
    """pyrender camera drawing with exactly :meth:`Camera.projection_matrix`."""

    matrix = np.eye(4)

    def get_projection_matrix(self, width=None, height=None):
        return self.matrix


def make_platform(width: int, height: int):
    name = os.environ.get("PYOPENGL_PLATFORM", "egl")
    if name == "egl":
        from pyrender.platforms import egl

        device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
        platform = egl.EGLPlatform(width, height, device=device)
    elif name == "osmesa":
        from pyrender.platforms.osmesa import OSMesaPlatform

        platform = OSMesaPlatform(width, height)
    else:
        raise ApiError(f"PYOPENGL_PLATFORM={name!r}: oslecs.render renders offscreen with 'egl' (or 'osmesa')")
    platform.init_context()
    platform.make_current()
    _log.info("offscreen GL through %s: %s", name, GL.glGetString(GL.GL_RENDERER).decode(errors="replace"))
    return platform


def release_platform(platform) -> None:
    """Destroy our context only: pyrender's eglTerminate would end every other renderer's context too."""
    if platform is None:
        return
    display, context = getattr(platform, "_egl_display", None), getattr(platform, "_egl_context", None)
    if display is None:
        platform.delete_context()
        return
    from OpenGL import EGL

    EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
    if context is not None:
        EGL.eglDestroyContext(display, context)
    # and no display: the platform's __del__ (delete_context) would terminate it, under the
    # contexts of every other renderer (an impostor atlas is drawn by a renderer within another's frame)
    platform._egl_context = platform._egl_display = None


def decode_texture(texture):
    """``pyrender.Texture`` of a model texture (None, with a warning, when it cannot be read)."""
    import imageio.v3 as iio

    source = texture.data if texture.data is not None else texture.path
    try:
        image = np.asarray(iio.imread(source))
    except Exception as e:  # any decoder failure: draw the base colour instead
        warnings.warn(FormatWarning(f"texture {texture.name!r}: cannot decode ({e}); drawing without it"),
                      stacklevel=3)
        return None
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.dtype != np.uint8:
        image = (image.astype(np.float64) * (255.0 / np.iinfo(image.dtype).max if image.dtype.kind in "iu" else 255.0))
        image = np.clip(np.round(image), 0, 255).astype(np.uint8)
    if image.shape[2] == 2:  # grey + alpha
        image = np.concatenate([np.repeat(image[:, :, :1], 3, axis=2), image[:, :, 1:]], axis=2)
    channels = "RGBA" if image.shape[2] == 4 else "RGB"
    sampler = pyrender.Sampler(magFilter=pyrender.constants.GLTF.LINEAR,
                               minFilter=pyrender.constants.GLTF.LINEAR_MIPMAP_LINEAR)
    return pyrender.Texture(source=np.ascontiguousarray(image[:, :, :4]), source_channels=channels, sampler=sampler)


# --------------------------------------------------------------------------------------------
# impostors
# --------------------------------------------------------------------------------------------
_IMPOSTOR_VS = """#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec2 uv;
layout(location = 2) in vec3 tint;
uniform mat4 VP;
out vec2 f_uv;
out vec3 f_tint;
void main() {
    gl_Position = VP * vec4(position, 1.0);
    f_uv = uv;
    f_tint = tint;
}
"""
_IMPOSTOR_FS = """#version 330 core
in vec2 f_uv;
in vec3 f_tint;
uniform sampler2D base;
uniform sampler2D fixed_part;
out vec4 frag_color;
void main() {
    vec4 b = texture(base, f_uv);
    if (b.a < 0.4) discard;
    // the sprites hold display (gamma 2.2) colours: the tint applies to linear ones, as on a mesh
    vec3 c = pow(b.rgb / b.a, vec3(2.2));
    vec3 f = pow(texture(fixed_part, f_uv).rgb / b.a, vec3(2.2));
    frag_color = vec4(pow(f + f_tint * (c - f), vec3(1.0 / 2.2)), 1.0);
}
"""
_FLOATS = 8  # position, uv, tint


def _texture(image: np.ndarray) -> int:
    tex = GL.glGenTextures(1)
    GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
    GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
    h, w = image.shape[:2]
    GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGBA8, w, h, 0, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE,
                    np.ascontiguousarray(image))
    GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR_MIPMAP_LINEAR)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE)
    return tex


class ImpostorBatch:
    """One atlas's impostors (:mod:`oslecs.impostors`): quads streamed each frame, one draw."""

    _program = None  # (context, program), shared by the batches of a context

    def __init__(self, atlas, capacity: int):
        from OpenGL.GL import shaders

        ctx = OpenGL.contextdata.getContext()
        if ImpostorBatch._program is None or ImpostorBatch._program[0] != ctx:
            program = shaders.compileProgram(shaders.compileShader(_IMPOSTOR_VS, GL.GL_VERTEX_SHADER),
                                             shaders.compileShader(_IMPOSTOR_FS, GL.GL_FRAGMENT_SHADER),
                                             validate=False)
            ImpostorBatch._program = (ctx, program)
        self.program = ImpostorBatch._program[1]
        self.atlas = atlas
        self.capacity = capacity
        self.textures = [_texture(atlas.base), _texture(atlas.fixed)]
        self.vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(self.vao)
        self.vbo = _new_buffer(capacity * 4 * _FLOATS * _F32)
        for loc, (size, at) in enumerate(((3, 0), (2, 3), (3, 5))):
            GL.glVertexAttribPointer(loc, size, GL.GL_FLOAT, GL.GL_FALSE, _FLOATS * _F32, ctypes.c_void_p(at * _F32))
            GL.glEnableVertexAttribArray(loc)
        quad = np.array([0, 1, 2, 0, 2, 3], np.uint32)
        index = (quad[None] + 4 * np.arange(capacity, dtype=np.uint32)[:, None]).reshape(-1)
        self.ebo = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, index.nbytes, index, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        self.count = 0

    def stream(self, corners: np.ndarray, uv: np.ndarray, tint: np.ndarray) -> None:
        """``corners (n, 4, 3)``, ``uv (n, 4, 2)``, ``tint (n, 3)``: this frame's quads."""
        n = len(corners)
        data = np.empty((n, 4, _FLOATS), np.float32)
        data[..., :3], data[..., 3:5], data[..., 5:] = corners, uv, np.asarray(tint, np.float32)[:, None]
        _write(self.vbo, data)
        self.count = n

    def draw(self, view_projection: np.ndarray) -> None:
        if not self.count:
            return
        GL.glUseProgram(self.program)
        GL.glUniformMatrix4fv(GL.glGetUniformLocation(self.program, "VP"), 1, GL.GL_TRUE,
                              np.ascontiguousarray(view_projection, np.float32))
        for unit, (name, tex) in enumerate(zip(("base", "fixed_part"), self.textures)):
            GL.glActiveTexture(GL.GL_TEXTURE0 + unit)
            GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
            GL.glUniform1i(GL.glGetUniformLocation(self.program, name), unit)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glBindVertexArray(self.vao)
        GL.glDrawElements(GL.GL_TRIANGLES, 6 * self.count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glBindVertexArray(0)
        GL.glUseProgram(0)

    def release(self) -> None:
        GL.glDeleteBuffers(2, [self.vbo, self.ebo])
        GL.glDeleteVertexArrays(1, [self.vao])
        GL.glDeleteTextures(self.textures)
        self.textures = []

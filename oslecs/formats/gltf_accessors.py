"""glTF 2.0 buffers, buffer views and accessors, decoded with numpy (used by :mod:`.gltf`).

Every size is checked against the buffer view and buffer it reads from *before* anything is
allocated, so a corrupt count fails at once with the numbers involved.
"""

from __future__ import annotations

import base64
import binascii
import urllib.parse
from pathlib import Path

import numpy as np

from ..errors import FormatError

#: componentType -> (numpy little-endian dtype, byte size)
COMPONENT_TYPES = {
    5120: np.dtype("<i1"),  # BYTE
    5121: np.dtype("<u1"),  # UNSIGNED_BYTE
    5122: np.dtype("<i2"),  # SHORT
    5123: np.dtype("<u2"),  # UNSIGNED_SHORT
    5125: np.dtype("<u4"),  # UNSIGNED_INT
    5126: np.dtype("<f4"),  # FLOAT
}
COMPONENT_NAMES = {5120: "BYTE", 5121: "UNSIGNED_BYTE", 5122: "SHORT", 5123: "UNSIGNED_SHORT",
                   5125: "UNSIGNED_INT", 5126: "FLOAT"}

#: type -> (columns, rows): a VECn is one column of n rows; MATn is n columns of n rows.
ACCESSOR_TYPES = {
    "SCALAR": (1, 1), "VEC2": (1, 2), "VEC3": (1, 3), "VEC4": (1, 4),
    "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4),
}

#: normalised integer -> float, glTF 2.0 section 3.11: (divisor, signed)
_NORMALISE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def uint(path, value, where, *, default=None, minimum=0):
    """``value`` as a Python int >= minimum (``default`` when None), else a FormatError."""
    if value is None:
        if default is None:
            raise FormatError(path, "required integer is missing", where=where)
        return default
    if not _is_int(value) or value < minimum:
        raise FormatError(path, f"expected an integer >= {minimum}, got {value!r}", where=where)
    return int(value)


def index(path, value, length, where, what):
    """``value`` as an index into a list of ``length`` items called ``what``."""
    if not _is_int(value) or not 0 <= value < length:
        raise FormatError(path, f"{what} index {value!r} is out of range (the file has {length} {what})",
                          where=where)
    return int(value)


def is_object(v) -> bool:
    """A JSON object (as a JSON view or a pygltflib dataclass), not a scalar or an array."""
    return v is not None and not isinstance(v, (bool, int, float, str, list, tuple, dict))


def need_object(path, v, where, *, optional=True):
    """``v`` if it is a JSON object (None allowed when ``optional``), else a FormatError."""
    if (v is None and optional) or is_object(v):
        return v
    raise FormatError(path, f"expected an object, got {v!r}", where=where)


def need_list(path, v, where, *, objects=False):
    """``v`` as a list (None -> []); with ``objects``, each item must be an object."""
    if v is None:
        return []
    if not isinstance(v, list):
        raise FormatError(path, f"expected an array, got {v!r}", where=where)
    if objects:
        for i, item in enumerate(v):
            need_object(path, item, f"{where}[{i}]", optional=False)
    return v


def decode_data_uri(path, uri: str, where: str):
    """``(bytes, mime type)`` of a ``data:`` URI."""
    head, sep, payload = uri[5:].partition(",")
    if not sep:
        raise FormatError(path, "malformed data: URI (no comma)", where=where)
    parts = head.split(";")
    mime = parts[0]
    try:
        if "base64" in parts[1:]:
            data = base64.b64decode(payload.strip(), validate=False)
        else:
            data = urllib.parse.unquote_to_bytes(payload)
    except (binascii.Error, ValueError) as e:
        raise FormatError(path, f"data: URI does not decode as base64 ({e})", where=where) from None
    return data, mime


def external_path(path: Path, uri: str) -> Path:
    """The file a relative (or file:) URI names, resolved beside the glTF file."""
    if uri.startswith("file://"):
        uri = uri[7:]
    return path.parent / urllib.parse.unquote(uri)


class Accessors:
    """Lazy, cached decoding of a document's buffers, buffer views and accessors."""

    def __init__(self, path: Path, doc, glb_bin: bytes | None):
        self.path = path
        self.doc = doc
        self.glb_bin = glb_bin
        self._buffers = {}
        self._raw = {}

    # ------------------------------------------------------------------ buffers
    def buffer(self, i: int) -> memoryview:
        if i in self._buffers:
            return self._buffers[i]
        where = f"buffers[{i}]"
        buf = self.doc.buffers[i]
        declared = uint(self.path, buf.byteLength, f"{where}.byteLength", minimum=0)
        uri = buf.uri
        if uri is None:
            if i != 0 or self.glb_bin is None:
                raise FormatError(self.path, "buffer has no uri and the file has no GLB BIN chunk for it",
                                  where=where)
            data = self.glb_bin
        elif not isinstance(uri, str):
            raise FormatError(self.path, f"uri must be a string, got {uri!r}", where=f"{where}.uri")
        elif uri.startswith("data:"):
            data, _ = decode_data_uri(self.path, uri, f"{where}.uri")
        else:
            target = external_path(self.path, uri)
            try:
                data = target.read_bytes()
            except OSError as e:
                reason = "not found" if isinstance(e, FileNotFoundError) else (e.strerror or str(e))
                raise FormatError(self.path, f"external buffer file {str(target)!r} (uri {uri!r}): {reason}",
                                  where=f"{where}.uri") from None
        if len(data) < declared:
            raise FormatError(self.path, f"byteLength is {declared} but the buffer data holds only "
                                         f"{len(data)} bytes (truncated?)", where=where)
        view = memoryview(data)[:declared]
        self._buffers[i] = view
        return view

    def buffer_view(self, i: int, where: str):
        """``(bytes of the view, byteStride or None)``, bounds checked."""
        doc = self.doc
        i = index(self.path, i, len(doc.bufferViews), where, "bufferViews")
        bv = doc.bufferViews[i]
        w = f"bufferViews[{i}]"
        b = index(self.path, bv.buffer, len(doc.buffers), f"{w}.buffer", "buffers")
        off = uint(self.path, bv.byteOffset, f"{w}.byteOffset", default=0)
        length = uint(self.path, bv.byteLength, f"{w}.byteLength")
        declared = uint(self.path, doc.buffers[b].byteLength, f"buffers[{b}].byteLength")
        if off + length > declared:
            raise FormatError(self.path, f"byteOffset {off} + byteLength {length} = {off + length} runs past "
                                         f"the {declared} bytes of buffers[{b}]", where=w)
        stride = bv.byteStride
        if stride is not None:
            stride = uint(self.path, stride, f"{w}.byteStride", minimum=1)
        return self.buffer(b)[off:off + length], stride

    # ---------------------------------------------------------------- accessors
    def raw(self, i: int, where: str = None) -> tuple[np.ndarray, object]:
        """``(array (count, n) in the stored dtype, accessor)`` with sparse substitution applied."""
        doc = self.doc
        i = index(self.path, i, len(doc.accessors), where or "accessors", "accessors")
        if i in self._raw:
            return self._raw[i], doc.accessors[i]
        acc = doc.accessors[i]
        w = f"accessors[{i}]"
        ctype = acc.componentType
        if not _is_int(ctype) or ctype not in COMPONENT_TYPES:
            raise FormatError(self.path, f"unknown component type {ctype!r} (expected one of "
                                         f"{', '.join(f'{k} {v}' for k, v in COMPONENT_NAMES.items())})",
                              where=f"{w}.componentType")
        if not isinstance(acc.type, str) or acc.type not in ACCESSOR_TYPES:
            raise FormatError(self.path, f"unknown accessor type {acc.type!r} (expected one of "
                                         f"{', '.join(ACCESSOR_TYPES)})", where=f"{w}.type")
        dtype = COMPONENT_TYPES[ctype]
        cols, rows = ACCESSOR_TYPES[acc.type]
        count = uint(self.path, acc.count, f"{w}.count")
        size = dtype.itemsize
        # Matrix columns start on 4-byte boundaries (MAT2/MAT3 of 1- and 2-byte components).
        col_stride = rows * size if cols == 1 else -(-(rows * size) // 4) * 4
        elem = cols * col_stride if cols > 1 else rows * size
        if acc.bufferView is None:
            if count * elem > 1 << 31:
                raise FormatError(self.path, f"count {count} x {elem} bytes without a bufferView is implausibly "
                                             "large (over 2 GiB of zeros)", where=w)
            out = np.zeros((count, cols * rows), dtype)
        else:
            data, stride = self.buffer_view(acc.bufferView, f"{w}.bufferView")
            off = uint(self.path, acc.byteOffset, f"{w}.byteOffset", default=0)
            stride = stride or elem
            if stride < elem:
                raise FormatError(self.path, f"byteStride {stride} of bufferViews[{acc.bufferView}] is smaller "
                                             f"than one {acc.type} of {COMPONENT_NAMES[ctype]} ({elem} bytes)", where=w)
            needed = off + (stride * (count - 1) + elem if count else 0)
            if needed > len(data):
                raise FormatError(self.path, f"count {count} x byteStride {stride} (element {elem} bytes) from "
                                             f"byteOffset {off} needs {needed} bytes, but bufferViews"
                                             f"[{acc.bufferView}] has only {len(data)}", where=w)
            if count:
                view = np.ndarray((count, cols, rows), dtype, buffer=data, offset=off,
                                  strides=(stride, col_stride, size))
                out = view.reshape(count, cols * rows).copy()
            else:
                out = np.zeros((0, cols * rows), dtype)
        if acc.sparse is not None:
            out = self._sparse(acc, out, dtype, elem, count, w)
        out.setflags(write=False)
        self._raw[i] = out
        return out, acc

    def _sparse(self, acc, out, dtype, elem, count, w):
        ws = f"{w}.sparse"
        sp = need_object(self.path, acc.sparse, ws)
        need_object(self.path, sp.indices, f"{ws}.indices")
        need_object(self.path, sp.values, f"{ws}.values")
        n = uint(self.path, sp.count, f"{ws}.count", minimum=1)
        if n > count:
            raise FormatError(self.path, f"sparse count {n} is larger than the accessor count {count}", where=ws)
        if sp.indices is None or sp.values is None:
            raise FormatError(self.path, "sparse accessor needs indices and values", where=ws)
        ictype = sp.indices.componentType
        if not _is_int(ictype) or ictype not in (5121, 5123, 5125):
            raise FormatError(self.path, f"sparse indices component type {ictype!r} must be 5121, 5123 or 5125",
                              where=f"{ws}.indices.componentType")
        idtype = COMPONENT_TYPES[ictype]
        idx = np.frombuffer(self._packed(sp.indices, n, idtype.itemsize, f"{ws}.indices"), idtype)
        idx = idx.astype(np.int64)
        if idx.size and idx.max() >= count:
            raise FormatError(self.path, f"sparse index {int(idx.max())} is past the accessor count {count}",
                              where=f"{ws}.indices")
        cols, rows = ACCESSOR_TYPES[acc.type]
        col_stride = elem // cols
        vals = self._packed(sp.values, n, elem, f"{ws}.values")
        vals = np.ndarray((n, cols, rows), dtype, buffer=vals, strides=(elem, col_stride, dtype.itemsize))
        out = out.copy()
        out[idx] = vals.reshape(n, cols * rows)
        return out

    def _packed(self, part, n, elem, where) -> bytes:
        """``n`` tightly packed elements of ``elem`` bytes (sparse indices / values), bounds checked."""
        if part.bufferView is None:
            raise FormatError(self.path, "bufferView is required", where=where)
        data, _ = self.buffer_view(part.bufferView, f"{where}.bufferView")
        off = uint(self.path, part.byteOffset, f"{where}.byteOffset", default=0)
        needed = off + n * elem
        if needed > len(data):
            raise FormatError(self.path, f"{n} elements of {elem} bytes from byteOffset {off} need {needed} bytes, "
                                         f"but bufferViews[{part.bufferView}] has only {len(data)}", where=where)
        return bytes(data[off:needed])

    def read(self, i, where: str, *, types=None, components=None, normalize=None) -> np.ndarray:
        """Accessor ``i`` as float64 ``(count, n)``.

        ``types``: allowed type strings; ``components``: allowed component types. Integer data is
        normalised when the accessor says ``normalized`` (or ``normalize=True`` forces it, as for
        animation outputs); glTF rules: ubyte/255, byte max(c/127, -1), ushort/65535, short
        max(c/32767, -1).
        """
        arr, acc = self.raw(i, where)
        w = f"accessors[{int(i)}]"
        if types is not None and acc.type not in types:
            raise FormatError(self.path, f"{where} must be {' or '.join(types)}, accessor is {acc.type}", where=w)
        ctype = acc.componentType
        if components is not None and ctype not in components:
            raise FormatError(self.path, f"{where} must have component type "
                                         f"{' or '.join(COMPONENT_NAMES[c] for c in components)}, accessor has "
                                         f"{COMPONENT_NAMES[ctype]}", where=w)
        with np.errstate(invalid="ignore"):  # a signalling nan in the file: callers refuse non-finite data
            out = arr.astype(np.float64)
        norm = bool(acc.normalized) if normalize is None else normalize
        if norm and ctype != 5126:
            if ctype == 5125:
                raise FormatError(self.path, "normalized UNSIGNED_INT is not allowed by glTF", where=w)
            out = out / _NORMALISE[ctype]
            if ctype in (5120, 5122):
                out = np.maximum(out, -1.0)
        return out

    def read_int(self, i, where: str, *, types=None, components=None) -> np.ndarray:
        """Accessor ``i`` as int64 (indices, joint indices): integer component types only."""
        arr, acc = self.raw(i, where)
        w = f"accessors[{int(i)}]"
        if types is not None and acc.type not in types:
            raise FormatError(self.path, f"{where} must be {' or '.join(types)}, accessor is {acc.type}", where=w)
        comps = components or (5121, 5123, 5125)
        if acc.componentType not in comps:
            raise FormatError(self.path, f"{where} must have component type "
                                         f"{' or '.join(COMPONENT_NAMES[c] for c in comps)}, accessor has "
                                         f"{COMPONENT_NAMES[acc.componentType]}", where=w)
        return arr.astype(np.int64)

    def image_bytes(self, view_index, where) -> bytes:
        data, _ = self.buffer_view(view_index, where)
        return bytes(data)

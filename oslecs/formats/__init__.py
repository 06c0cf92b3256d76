"""File-format plugins: one module per format, looked up by file extension."""

from __future__ import annotations

import importlib
import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import FormatError
from ..limits import MAX_MAGNITUDE

if TYPE_CHECKING:
    from ..model import Model

_log = logging.getLogger(__name__)

#: Extension (lower case, with the dot) -> "module:function" of its loader. A loader takes the
#: path and keyword options and returns an :class:`oslecs.Model`.
def storable(value: float) -> bool:
    """``value`` is finite and at most :data:`~oslecs.limits.MAX_MAGNITUDE` in magnitude (a file's
    1e300 is refused where it is, not found later as an infinity or a nan in float32 geometry)."""
    return -MAX_MAGNITUDE <= value <= MAX_MAGNITUDE


LOADERS = {
    ".bvh": "oslecs.formats.bvh:load",
    ".glb": "oslecs.formats.gltf:load",
    ".gltf": "oslecs.formats.gltf:load",
    ".md5mesh": "oslecs.formats.md5:load",
    ".md5anim": "oslecs.formats.md5:load",
}


def check_readable(path: str | os.PathLike) -> Path:
    """The path as a Path, or a FormatError saying why it cannot be read as a file."""
    path = Path(os.fspath(path))
    if not path.exists():
        raise FormatError(path, "no such file")
    if path.is_dir():
        raise FormatError(path, "is a directory, expected a model or motion file")
    if not os.access(path, os.R_OK):
        raise FormatError(path, "file is not readable (permission denied)")
    return path


def read_text(path: str | os.PathLike) -> tuple[Path, str]:
    """Read a text format's file; bad encodings become a FormatError."""
    path = check_readable(path)
    data = path.read_bytes()
    if not data.strip():
        raise FormatError(path, "file is empty")
    try:
        return path, data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return path, data.decode("latin-1")


def load(path: str | os.PathLike, **options) -> Model:
    """Load any supported file by its extension (see :data:`LOADERS`)."""
    path = check_readable(path)
    ext = path.suffix.lower()
    target = LOADERS.get(ext)
    if target is None:
        raise FormatError(path, f"unknown file type {ext or '(no extension)'!r}; supported: "
                                f"{', '.join(sorted(LOADERS))}")
    module, func = target.split(":")
    start = time.perf_counter()
    model = getattr(importlib.import_module(module), func)(path, **options)
    _log.debug("loaded %s in %.0f ms: %r", path, (time.perf_counter() - start) * 1e3, model)
    return model

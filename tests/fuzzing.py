"""Fuzz targets for every loader and the scene parser: seeds, mutations (hypothesis strategies)
and the check each input must pass.

A target reads one input the way a user's file is read (a file on disk, by oslecs.load or
read_scene). The input passes when reading it returns, or raises an oslecs error (a FormatError,
SceneError or ApiError: one clear line), within :data:`TIME_LIMIT` seconds and with less than
:data:`MEMORY_LIMIT` bytes allocated at its peak (tracemalloc, which numpy reports to). Anything
else (another exception, a numpy RuntimeWarning such as an overflow, a slow or greedy input) is
a finding.

Seeds are small valid files made here (a BVH of the procedural humanoid, a glTF skinned leg as
.gltf and .glb, the MD5 mesh and anim of the loader tests, a scene), plus the small files of
``../shared/assets`` when it is there. Mutations are byte-level (flips, cuts, copies, inserted
tokens such as ``-1``, ``nan`` or ``4294967295``), token-level for text (a number replaced by a
lying count) and structure-aware for glTF JSON and scenes (a leaf of the document replaced or
removed, lengths of a GLB rewritten to match or left to lie).

Used by tests/test_fuzz.py (a short slice with a fixed seed) and benchmarks/fuzz.py (the long run).
"""

from __future__ import annotations

import json
import re
import struct
import time
import tracemalloc
import warnings
from functools import lru_cache
from pathlib import Path

from hypothesis import strategies as st

TIME_LIMIT = 5.0
MEMORY_LIMIT = 1 << 30

INTERESTING_NUMBERS = ["-1", "0", "1", "-0", "nan", "inf", "-inf", "1e309", "2147483647", "2147483648", "4294967295",
                       "4294967296", "99999999999", "1e12", "-99999999", "0.5", "3.4e38", "1e-320", "1e300", "-3.5e38"]
INTERESTING_BYTES = [s.encode() for s in INTERESTING_NUMBERS] + [b"{", b"}", b"(", b")", b"[", b"]", b'"', b"\x00",
                                                                   b"\n", b"\r\n", b" ", b"\xff\xfe", b"#", b"="]
INTERESTING_VALUES = [-1, 0, 1, 3, 2 ** 31, 2 ** 32 + 5, 10 ** 12, 1e308, -1e308, 1e20, 0.5, "x", "", None, [], {}, True,
                      [0, 0, 0], [1e12] * 4]


# -- seeds ----------------------------------------------------------------------------------------

def _shared_seeds(*relpaths) -> list:
    from tests.shared import SHARED

    out = []
    for rel in relpaths:
        path = Path(SHARED) / "assets" / rel
        if path.is_file():
            data = path.read_bytes()
            out.append(_short_bvh(data, 5) if rel.endswith(".bvh") else data)  # (a real convention, small)
    return out


def _short_bvh(data: bytes, frames: int) -> bytes:
    """The hierarchy of a BVH file and its first ``frames`` frames."""
    head, _, motion = data.partition(b"MOTION")
    lines = motion.split(b"\n")[:frames + 3]  # "", "Frames: n", "Frame Time: t", the frames
    return head + b"MOTION" + b"\n".join(lines).replace(re.search(rb"Frames:\s*\d+", motion).group(),
                                                        b"Frames: %d" % frames) + b"\n"


@lru_cache(maxsize=None)
def seeds(target: str) -> tuple:
    """Valid inputs of ``target`` to mutate (bytes)."""
    import tempfile

    if target == "bvh":
        from oslecs.export import save_bvh
        from oslecs.humanoid import humanoid

        model = humanoid()
        with tempfile.TemporaryDirectory() as d:
            path = save_bvh(model, model.clips["walk"], Path(d) / "walk.bvh", fps=10)
            mine = path.read_bytes()
        return (_short_bvh(mine, 4),) + tuple(_shared_seeds("bvh/cmu_motionbuilder/walk.bvh", "bvh/bandai_namco/"
                                              "dataset-1_walk_normal_001.bvh", "bvh/misc/Boxing_Toes.bvh"))
    if target in ("gltf", "glb"):
        from tests.test_formats_gltf import Builder, _skinned_leg

        b = Builder()
        _skinned_leg(b)
        b.animation([(1, "rotation", [0.0, 1.0], [[0, 0, 0, 1], [0, 0, 0.38, 0.92]], "LINEAR"),
                     (2, "translation", [0.0, 0.5, 1.0], [[0, 1, 0]] * 3, "STEP")], name="bend")
        kind = "glb" if target == "glb" else "data"
        with tempfile.TemporaryDirectory() as d:
            mine = b.write(Path(d), kind=kind).read_bytes()
            other = _accessor_variety().write(Path(d), kind=kind).read_bytes()
        shared = ("gltf/khronos/RiggedSimple.glb",) if target == "glb" else ("gltf/khronos/SimpleSkin.gltf",)
        return (mine, other) + tuple(_shared_seeds(*shared))
    if target == "md5mesh":
        from tests.test_formats_md5 import MESH

        return (MESH.encode(),) + tuple(_shared_seeds("md5/simplecube/SimpleCube.md5mesh"))
    if target == "md5anim":
        from tests.test_formats_md5 import ANIM

        return (ANIM.encode(),)
    if target in ("scene", "scene_run"):
        from tests.test_determinism import SCENE
        from tests.test_validation import BASE, document

        return (document(BASE).encode(), SCENE.encode())
    raise KeyError(target)


def _accessor_variety():
    """A glTF whose accessors use what the skinned leg does not: an interleaved view (byteStride),
    normalized integers, a sparse accessor, indices, a normalized-short rotation track."""
    import numpy as np

    from tests.test_formats_gltf import Builder

    b = Builder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "<f4")
    uv = np.array([[0, 0], [65535, 0], [0, 32768], [1, 1]], "<u2")
    col = np.array([[255, 0, 0, 255], [0, 255, 0, 128], [0, 0, 255, 0], [9, 9, 9, 9]], "<u1")
    rows = b"".join(p.tobytes() + u.tobytes() + c.tobytes() + b"\0" * 4 for p, u, c in zip(pos, uv, col))
    v = b.view(rows, stride=24)
    idx = b.view(np.array([1, 3], "<u2").tobytes())
    vals = b.view(np.array([[0, 0, 1], [0, 0, 2]], "<f4").tobytes())
    sparse = {"count": 2, "indices": {"bufferView": idx, "componentType": 5123}, "values": {"bufferView": vals}}
    prim = {"attributes": {"POSITION": b.accessor(v, 5126, "VEC3", 4, sparse=sparse),
                           "TEXCOORD_0": b.accessor(v, 5123, "VEC2", 4, offset=12, normalized=True),
                           "COLOR_0": b.accessor(v, 5121, "VEC4", 4, offset=16, normalized=True)},
            "indices": b.add([0, 1, 2, 2, 1, 3], "SCALAR", 5123)}
    b.node(name="spin", mesh=b.mesh([prim], name="quad"))
    b.animation([(0, "rotation", [0.0, 1.0], [[0, 0, 0, 1]] * 2, "LINEAR")], name="spin")
    b.doc["animations"][0]["samplers"][0]["output"] = b.add([[0, 0, 0, 32767], [0, 0, 23170, 23170]], "VEC4",
                                                            5122, normalized=True)
    return b


#: ``scene_run``: a scene that validates must also build into a world and step a frame (the
#: run's own checks of memory and output aside, nothing may fail after validation said ok).
TARGETS = ("bvh", "gltf", "glb", "md5mesh", "md5anim", "scene", "scene_run")
SUFFIX = {"bvh": ".bvh", "gltf": ".gltf", "glb": ".glb", "md5mesh": ".md5mesh", "md5anim": ".md5anim",
          "scene": ".toml", "scene_run": ".toml"}


# -- mutations ------------------------------------------------------------------------------------

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _byte_edit(data: bytes, kind: str, at: float, length: int, token: bytes) -> bytes:
    i = int(at * len(data))
    if kind == "flip":
        return data[:i] + bytes([token[0] if token else 0]) + data[i + 1:]
    if kind == "delete":
        return data[:i] + data[i + length:]
    if kind == "copy":
        return data[:i] + data[i:i + length] + data[i:]
    if kind == "insert":
        return data[:i] + token + data[i:]
    if kind == "truncate":
        return data[:i]
    if kind == "number":  # the k-th number of a text replaced by a lying one
        found = list(_NUMBER.finditer(data))
        if not found:
            return data
        m = found[int(at * len(found)) % len(found)]
        return data[:m.start()] + token + data[m.end():]
    if kind == "line":  # a line removed or doubled
        lines = data.split(b"\n")
        k = int(at * len(lines)) % len(lines)
        return b"\n".join(lines[:k] + (lines[k:k + 1] * 2 if length % 2 else []) + lines[k + 1:])
    raise KeyError(kind)


@st.composite
def byte_mutants(draw, target: str) -> bytes:
    data = draw(st.sampled_from(seeds(target)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "delete", "copy", "insert", "truncate", "number", "number", "line"]))
        token = draw(st.one_of(st.sampled_from(INTERESTING_BYTES), st.binary(min_size=1, max_size=4)))
        if kind == "number":
            token = draw(st.sampled_from(INTERESTING_NUMBERS)).encode()
        data = _byte_edit(data, kind, draw(st.floats(0, 1, exclude_max=True)), draw(st.integers(1, 64)), token)
    return data


def _leaves(node, path=()):
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, path + (i,))


def _edit_tree(doc, path, value, remove: bool):
    if not path:
        return value
    node = doc
    for seg in path[:-1]:
        node = node[seg]
    if remove:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@st.composite
def tree_mutants(draw, doc):
    """``doc`` (parsed JSON or TOML) with 1-3 leaves replaced by interesting values, removed, or an
    unknown key added."""
    import copy

    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_leaves(doc))
        path = paths[draw(st.integers(0, len(paths) - 1))]
        how = draw(st.sampled_from(["set", "set", "remove", "add"]))
        if how == "add":
            node = doc
            for seg in path:
                node = node[seg]
            if isinstance(node, dict):
                node[draw(st.sampled_from(["extra", "count", "byteLength", "x"]))] = copy.deepcopy(draw(
                    st.sampled_from(INTERESTING_VALUES)))
            continue
        if how == "remove" and path:
            doc = _edit_tree(doc, path, None, True)
            continue
        doc = _edit_tree(doc, path, copy.deepcopy(draw(st.sampled_from(INTERESTING_VALUES))), False)
    return doc


def _without_none(node):
    if isinstance(node, dict):
        return {k: _without_none(v) for k, v in node.items() if v is not None}
    if isinstance(node, list):
        return [_without_none(v) for v in node if v is not None]
    return node


def _glb_parts(data: bytes):
    jlen = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + jlen]), data[20 + jlen:]


def _glb(doc, rest: bytes) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


@st.composite
def structured_mutants(draw, target: str) -> bytes:
    data = draw(st.sampled_from(seeds(target)))
    if target == "glb":
        doc, rest = _glb_parts(data)
        return _glb(draw(tree_mutants(doc)), rest)
    if target == "gltf":
        return json.dumps(draw(tree_mutants(json.loads(data)))).encode()
    if target in ("scene", "scene_run"):
        import tomllib

        from tests.test_validation import document

        doc = _without_none(draw(tree_mutants(tomllib.loads(data.decode()))))  # (TOML has no null)
        return document(doc if isinstance(doc, dict) else {} if doc is None else {"x": doc}).encode()
    return draw(byte_mutants(target))


def inputs(target: str):
    """The strategy of ``target``'s inputs: byte-level and structure-aware mutants of its seeds."""
    return st.one_of(byte_mutants(target), structured_mutants(target))


# -- the check ------------------------------------------------------------------------------------

class Finding(Exception):
    """An input the reader did not handle: an exception other than oslecs's, too slow, too greedy."""


def _read_scene_cached_models():
    """read_scene with models loaded once per path (the procedural humanoid takes 30 ms to build;
    the parser, not the model builder, is the target)."""
    import oslecs.scene as scene

    if not hasattr(scene, "_fuzz_original_load"):
        scene._fuzz_original_load = scene._load_model
        scene._load_model = lru_cache(maxsize=8)(scene._fuzz_original_load)
    return scene.read_scene


class BuildFailed(Exception):
    """A scene that validated did not build and step (not an oslecs error: a finding)."""


def read(target: str, path: Path):
    if target == "scene":
        return _read_scene_cached_models()(path)
    if target == "scene_run":
        from oslecs.errors import OslecsError
        from oslecs.runner import build, check_resources

        scene = _read_scene_cached_models()(path)
        check_resources(scene)  # (what `oslecs validate` checks besides the file)
        try:
            build(scene).world.step(1 / 30)
        except OslecsError as e:
            raise BuildFailed(f"validated, then failed to build: {e}") from e
        return scene
    import oslecs

    return oslecs.load(path)


def warm_up(target: str, path: Path) -> None:
    """Read ``target``'s seeds once: the first reads pay one-time costs (imports, loading compiled
    kernels) that are no input's."""
    for data in seeds(target):
        check(target, data, path, time_limit=float("inf"))


def check(target: str, data: bytes, path: Path, time_limit: float = TIME_LIMIT) -> dict:
    """Read ``data`` as a ``target`` file at ``path``; raise :class:`Finding` unless it passes.
    Returns what happened: ``{"outcome": "ok" | error type, "seconds", "peak_bytes"}``."""
    from oslecs.errors import OslecsError

    path.write_bytes(data)
    outcome = "ok"
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    tracemalloc.reset_peak()
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a loader's FormatWarning is its business...
            warnings.simplefilter("error", RuntimeWarning)  # ...numpy's overflow or invalid value is a finding
            read(target, path)
    except OslecsError as e:
        outcome = type(e).__name__
    except RecursionError as e:
        raise Finding(f"{target}: RecursionError: {e}") from e
    except Exception as e:
        raise Finding(f"{target}: {type(e).__name__}: {e}") from e
    finally:
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
        if not tracing:
            tracemalloc.stop()
    if seconds > time_limit:
        raise Finding(f"{target}: took {seconds:.1f} s")
    if peak > MEMORY_LIMIT:
        raise Finding(f"{target}: allocated {peak / 2 ** 30:.2f} GiB at its peak")
    return {"outcome": outcome, "seconds": seconds, "peak_bytes": peak}

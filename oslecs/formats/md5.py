"""Doom 3 MD5 loader: ``.md5mesh`` skinned meshes and ``.md5anim`` joint animations."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ApiError, FormatError
from ..model import ROTATION, TRANSLATION, Clip, Material, Model, Primitive, Skeleton, SkinnedMesh, Texture
from ..procedural import bone_mesh, vertex_normals
from ..transforms import compose_trs, quat_multiply, quat_normalize, quat_to_matrix
from . import read_text, storable

TEXTURE_EXTENSIONS = (".png", ".tga", ".jpg")
_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".tga": "image/x-tga"}
_INT = re.compile(r"[+-]?\d+\Z")
# After optional blanks: a // comment, a /* opener, a quoted string, or punctuation / a bare word.
_LEX = re.compile(r'\s*(?:(//)|(/\*)|("[^"]*"?)|([(){}]|(?:[^\s(){}"/]|/(?![/*]))+))')


def md5_quaternion(xyz) -> np.ndarray:
    """xyzw quaternions ``(..., 4)`` from MD5 orientations ``(..., 3)``: w = -sqrt(1 - |xyz|^2), 0 if negative.

    With column vectors this is the convention under which every weight of a vertex lands on the
    same point (assimp's; Doom 3 writes +sqrt but multiplies row vectors: the same rotation).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    w = -np.sqrt(np.maximum(1.0 - np.sum(xyz * xyz, axis=-1), 0.0))
    return np.concatenate([xyz, w[..., None]], axis=-1)


def _show(tok) -> str:
    return "end of file" if tok is None else repr(tok if len(tok) <= 40 else tok[:37] + "...")


def _tokenize(path, text):
    """Tokens, their 1-based lines and the number of lines; quoted strings keep their quotes."""
    toks, lines = [], []
    block = None  # line of an open /* comment
    rows = text.split("\n")
    for n, row in enumerate(rows, 1):
        if block is None and '"' not in row and "/" not in row:  # the common case, and fast
            parts = row.replace("(", " ( ").replace(")", " ) ").replace("{", " { ").replace("}", " } ").split()
            toks.extend(parts)
            lines.extend([n] * len(parts))
            continue
        pos = 0
        while pos < len(row):
            if block is not None:
                end = row.find("*/", pos)
                if end < 0:
                    break
                pos, block = end + 2, None
                continue
            m = _LEX.match(row, pos)
            if m is None or m.group(1):
                break
            pos = m.end()
            if m.group(2):
                block = n
                continue
            tok = m.group(3) or m.group(4)
            if tok.startswith('"') and (len(tok) < 2 or not tok.endswith('"')):
                raise FormatError(path, f"unterminated quoted string {_show(tok)}; expected a closing '\"' on the "
                                        "same line", line=n)
            toks.append(tok)
            lines.append(n)
    if block is not None:
        raise FormatError(path, f"'/*' comment opened on line {block} is never closed; expected '*/'", line=len(rows))
    return toks, lines, len(rows)


class _Reader:
    """Cursor over the tokens of one file; every failure is a FormatError with a line."""

    def __init__(self, path, text):
        self.path = path
        self.toks, self.lines, self.last_line = _tokenize(path, text)
        self.i, self.n, self.inside = 0, len(self.toks), ""
        self.found = {}  # the top-level keywords read so far (see sections)

    @property
    def line(self) -> int:
        """Line of the next token (the last line at the end of the file)."""
        return self.lines[self.i] if self.i < self.n else self.last_line

    def fail(self, message, line=None) -> FormatError:
        """An error at ``line``, by default the line of the token just read."""
        return FormatError(self.path, message, line=line or (self.lines[self.i - 1] if self.i else 1))

    def peek(self):
        return self.toks[self.i] if self.i < self.n else None

    def take(self, expected: str) -> str:
        if self.i >= self.n:
            raise self.fail(f"unexpected end of file{self.inside}; expected {expected}", self.last_line)
        self.i += 1
        return self.toks[self.i - 1]

    def expect(self, word: str, what: str = ""):
        tok = self.take(repr(word) + what)
        if tok != word:
            raise self.fail(f"found {_show(tok)}; expected {word!r}{what}")

    def integer(self, what: str, minimum=None, limit=2**31 - 1) -> int:
        """An integer; only counts (``limit=None``) may exceed 32 bits, so indices fit any array."""
        tok = self.take(f"an integer ({what})")
        if not _INT.match(tok):
            raise self.fail(f"found {_show(tok)}; expected an integer ({what})")
        if minimum is not None and int(tok) < minimum:
            raise self.fail(f"{what} is {int(tok)}; expected at least {minimum}")
        if limit is not None and abs(int(tok)) > limit:
            raise self.fail(f"{what} is {_show(tok)}; expected an integer between -{limit} and {limit}")
        return int(tok)

    def index(self, kind: str, expected: int) -> int:
        k = self.integer(f"{kind} index")
        if k != expected:
            raise self.fail(f"{kind} {k} found; expected {kind} {expected} ({kind}s are numbered 0, 1, 2, ... in "
                            "order, none missing)")
        return k

    def number(self, what: str) -> float:
        tok = self.take(f"a number ({what})")
        try:
            value = float(tok)
        except ValueError:
            raise self.fail(f"found {_show(tok)}; expected a number ({what})") from None
        if not storable(value):
            raise self.fail(f"found {_show(tok)} ({what}); expected a finite number (|x| <= 1e15)")
        return value

    def string(self, what: str) -> str:
        tok = self.take(f"a quoted string ({what})")
        if not tok.startswith('"'):
            raise self.fail(f"found {_show(tok)}; expected a quoted string ({what})")
        return tok[1:-1]

    def vector(self, size: int, what: str) -> list:
        self.expect("(", f" opening the {what}")
        out = [self.number(f"{what} {'xyz'[k]}") for k in range(size)]
        self.expect(")", f" closing the {what} ({size} numbers)")
        return out

    def block(self, name: str, entry) -> list:
        """``{ entry entry ... }``: the list of what ``entry(reader, count so far)`` returns."""
        outer, line = self.inside, self.lines[self.i - 1]
        self.expect("{", f" after {name!r}")
        self.inside, items = f" inside the {name!r} block opened on line {line}", []
        while self.peek() != "}":
            items.append(entry(self, len(items)))
        self.i += 1
        self.inside = outer
        return items

    def numbers_in_block(self, count: int, what: str) -> list:
        """``{`` ``count`` numbers ``}``, converted in one go when the block is well formed."""
        line = self.lines[self.i - 1]
        self.expect("{", f" after {what!r}")
        try:
            values = [float(t) for t in self.toks[self.i:self.i + count]]
            if len(values) == count and all(map(storable, values)) and self.peek_at(count) == "}":
                self.i += count + 1
                return values
        except ValueError:
            pass
        self.inside, values = f" inside {what} (opened on line {line})", []
        while self.peek() != "}":
            values.append(self.number(f"value {len(values)} of {what}"))
        self.i, self.inside = self.i + 1, ""
        if len(values) != count:
            raise self.fail(f"{what} has {len(values)} values; expected {count} (numAnimatedComponents)", line)
        return values

    def peek_at(self, offset: int):
        return self.toks[self.i + offset] if self.i + offset < self.n else None

    def sections(self, handlers: dict, repeated=()) -> dict:
        """Top level after ``MD5Version 10``: ``{keyword: (value, line)}``, repeated keywords as lists."""
        tok = self.take("'MD5Version 10'")
        if tok != "MD5Version":
            raise self.fail(f"found {_show(tok)}; expected 'MD5Version 10' at the start of an MD5 file")
        version = self.integer("MD5Version")
        if version != 10:
            raise self.fail(f"MD5Version {version} is not supported; expected 10 (Doom 3)")
        found = self.found
        while self.i < self.n:
            key = self.take("a keyword")
            if key not in handlers:
                raise self.fail(f"found {_show(key)}; expected one of {', '.join(handlers)}")
            line = self.lines[self.i - 1]
            if key in repeated:
                items = found.setdefault(key, ([], line))[0]
                items.append(handlers[key](self, len(items)))
            elif key in found:
                raise self.fail(f"{key!r} appears twice (first on line {found[key][1]})")
            else:
                found[key] = (handlers[key](self, 0), line)
        return found

    def counted(self, found: dict, key: str, have: int, entries: str, line=None):
        """Check that ``key`` was given and says ``have``; returns its value."""
        if key not in found:
            raise self.fail(f"no {key!r} in the file; expected '{key} <count>'", line or self.last_line)
        if found[key][0] != have:
            raise self.fail(f"{key} is {found[key][0]} but the file lists {have} {entries}", found[key][1])
        return have


def _check_parents(path, names, parents, lines):
    count = len(names)
    for j, p in enumerate(parents):
        what = f"joint {j} ({names[j]!r}) has parent {p}"
        if p < -1 or p >= count:
            raise FormatError(path, f"{what}, outside the joints 0..{count - 1} (or -1 for a root)", line=lines[j])
        if p >= j:
            chain, k = [j], p
            while k >= 0 and k not in chain:
                chain.append(k)
                k = parents[k]
            if k in chain:
                loop = " -> ".join(repr(names[c]) for c in chain[chain.index(k):] + [k])
                raise FormatError(path, f"{what}: the parents form a cycle {loop}; expected a tree with every parent "
                                        "listed before its children", line=lines[j])
            raise FormatError(path, f"{what} ({names[p]!r}), which comes after it; MD5 lists every parent before "
                                    "its children", line=lines[j])


@dataclass
class MeshBlock:
    """One ``mesh { }`` block as written: per vert (V), tri (T) and weight (W); tris clockwise."""

    index: int
    shader: str
    uvs: np.ndarray  # (V, 2) float64
    weight_start: np.ndarray  # (V,) int64
    weight_count: np.ndarray  # (V,) int64
    triangles: np.ndarray  # (T, 3) int64
    weight_joint: np.ndarray  # (W,) int64
    weight_bias: np.ndarray  # (W,) float64
    weight_pos: np.ndarray  # (W, 3) float64, in the joint's frame
    weight_lines: np.ndarray  # (W,) int64, for error messages


@dataclass
class MeshFile:
    """A parsed, validated ``.md5mesh``: joints (J) in model space and the mesh blocks."""

    path: Path
    commandline: str
    names: list
    parents: np.ndarray  # (J,) int64
    positions: np.ndarray  # (J, 3) float64
    orientations: np.ndarray  # (J, 3) float64, xyz of the quaternion (see md5_quaternion)
    meshes: list


@dataclass
class AnimFile:
    """A parsed, validated ``.md5anim``: hierarchy (J), bounds and baseframe, frames (F) of C components."""

    path: Path
    commandline: str
    frame_rate: float
    names: list
    parents: np.ndarray  # (J,) int64
    flags: np.ndarray  # (J,) int64, bits 1 Tx, 2 Ty, 4 Tz, 8 Qx, 16 Qy, 32 Qz
    start: np.ndarray  # (J,) int64, first component of the joint in a frame
    joint_lines: list
    num_joints_line: int
    bounds: np.ndarray  # (F, 2, 3) float64
    base_pos: np.ndarray  # (J, 3) float64
    base_orient: np.ndarray  # (J, 3) float64
    components: np.ndarray  # (F, C) float64

    def pose(self):
        """Per frame, each joint relative to its parent: ``(F, J, 3)`` positions, ``(F, J, 4)`` xyzw."""
        base = np.concatenate([self.base_pos, self.base_orient], axis=1)
        pose = np.broadcast_to(base, (len(self.components),) + base.shape).copy()
        for j, (flags, k) in enumerate(zip(self.flags, self.start)):
            for bit in range(6):
                if flags & (1 << bit):
                    pose[:, j, bit] = self.components[:, k]
                    k += 1
        return pose[..., :3], md5_quaternion(pose[..., 3:])


def _vert(r, k):
    line = r.lines[r.i - 1]
    u, v = r.vector(2, f"texture coordinate of vert {k}")
    return u, v, r.integer(f"weightStart of vert {k}", 0), r.integer(f"weightCount of vert {k}", 1), line


def _tri(r, k):
    line = r.lines[r.i - 1]
    return (*[r.integer(f"vertex {c} of tri {k}") for c in range(3)], line)


def _weight(r, k):
    line = r.lines[r.i - 1]
    joint = r.integer(f"joint of weight {k}", 0)
    bias = r.number(f"bias of weight {k}")
    if bias < 0:
        raise r.fail(f"bias of weight {k} is {bias}; expected a value >= 0")
    return joint, bias, *r.vector(3, f"position of weight {k}"), line


def _mesh_block(r: _Reader, index: int) -> MeshBlock:
    line = r.lines[r.i - 1]
    shader, counts, entries = "", {}, {"vert": [], "tri": [], "weight": []}
    readers = {"vert": _vert, "tri": _tri, "weight": _weight}

    def body(r, _):
        nonlocal shader
        key = r.take("a mesh keyword (shader, numverts, vert, numtris, tri, numweights, weight) or '}'")
        if key in entries:
            items = entries[key]
            items.append(readers[key](r, r.index(key, len(items))))
        elif key == "shader":
            shader = r.string("shader")
        elif key in ("numverts", "numtris", "numweights"):
            if key in counts:
                raise r.fail(f"{key!r} appears twice in mesh block {index} (first on line {counts[key][1]})")
            counts[key] = (r.integer(key, 0, None), r.lines[r.i - 1])
        else:
            raise r.fail(f"found {_show(key)} in mesh block {index}; expected shader, numverts, vert, numtris, tri, "
                         "numweights, weight or '}'")

    r.block("mesh", body)
    for key in entries:
        r.counted(counts, f"num{key}s", len(entries[key]), f"'{key}' entries in mesh block {index}", line)
    vert = np.array(entries["vert"], dtype=np.float64).reshape(-1, 5)
    tri = np.array(entries["tri"], dtype=np.int64).reshape(-1, 4)
    weight = np.array(entries["weight"], dtype=np.float64).reshape(-1, 6)
    bad = np.flatnonzero(((tri[:, :3] < 0) | (tri[:, :3] >= len(vert))).any(axis=1))
    if bad.size:
        t = int(bad[0])
        raise r.fail(f"tri {t} uses vertices {tri[t, :3].tolist()}, outside the {len(vert)} vertices of mesh block "
                     f"{index} (0..{len(vert) - 1})", int(tri[t, 3]))
    start, count = vert[:, 2].astype(np.int64), vert[:, 3].astype(np.int64)
    bad = np.flatnonzero(start + count > len(weight))
    if bad.size:
        v = int(bad[0])
        raise r.fail(f"vert {v} uses weights {start[v]}..{start[v] + count[v] - 1} (weightStart {start[v]}, "
                     f"weightCount {count[v]}), but mesh block {index} has {len(weight)} weights", int(vert[v, 4]))
    total = np.array([weight[a:a + c, 1].sum() for a, c in zip(start, count)])
    if np.any(total <= 0):
        v = int(np.flatnonzero(total <= 0)[0])
        raise r.fail(f"the weights of vert {v} have biases summing to 0; expected a positive sum", int(vert[v, 4]))
    return MeshBlock(index, shader, vert[:, :2], start, count, tri[:, :3], weight[:, 0].astype(np.int64),
                     weight[:, 1], weight[:, 2:5], weight[:, 5].astype(np.int64))


def _joint(r, _):
    line, name = r.line, r.string("joint name")
    parent = r.integer(f"parent index of joint {name!r}")
    return name, parent, r.vector(3, f"position of joint {name!r}"), r.vector(3, f"orientation of joint {name!r}"), line


def parse_mesh(path, text=None) -> MeshFile:
    """Parse and validate a ``.md5mesh`` (a FormatError with the line on any mistake)."""
    if text is None:
        path, text = read_text(path)
    r = _Reader(Path(path), text)
    found = r.sections({"commandline": lambda r, _: r.string("commandline"),
                        "numJoints": lambda r, _: r.integer("numJoints", 0, None),
                        "numMeshes": lambda r, _: r.integer("numMeshes", 0, None),
                        "joints": lambda r, _: r.block("joints", _joint), "mesh": _mesh_block}, repeated=("mesh",))
    if "joints" not in found:
        raise r.fail("no 'joints' block in the file; expected 'joints { ... }'", r.last_line)
    joints = found["joints"][0]
    meshes = found.get("mesh", ([], 0))[0]
    r.counted(found, "numJoints", len(joints), "joints in its 'joints' block")
    r.counted(found, "numMeshes", len(meshes), "'mesh' blocks")
    names = [j[0] for j in joints]
    parents = np.array([j[1] for j in joints], dtype=np.int64)
    _check_parents(r.path, names, parents, [j[4] for j in joints])
    for b in meshes:
        bad = np.flatnonzero(b.weight_joint >= len(names))
        if bad.size:
            w = int(bad[0])
            raise r.fail(f"weight {w} of mesh block {b.index} names joint {b.weight_joint[w]}, but there are "
                         f"{len(names)} joints (0..{len(names) - 1})", int(b.weight_lines[w]))
    return MeshFile(r.path, found.get("commandline", ("",))[0], names, parents,
                    np.array([j[2] for j in joints], dtype=np.float64).reshape(-1, 3),
                    np.array([j[3] for j in joints], dtype=np.float64).reshape(-1, 3), meshes)


def _hierarchy_entry(r, _):
    line, name = r.line, r.string("joint name")
    parent = r.integer(f"parent index of joint {name!r}")
    flags = r.integer(f"flags of joint {name!r}", 0)
    if flags > 63:
        raise r.fail(f"flags of joint {name!r} are {flags}; expected a sum of the bits 1 Tx, 2 Ty, 4 Tz, 8 Qx, "
                     "16 Qy, 32 Qz (0..63)")
    return name, parent, flags, r.integer(f"startIndex of joint {name!r}", 0), line


def _frame_rate(r, _):
    rate = r.number("frameRate")
    if not 1e-3 <= rate <= 1e6:
        raise r.fail(f"frameRate is {rate:g}; expected frames per second from 0.001 to 1000000")
    return rate


def _frame(r, k):
    r.index("frame", k)
    if "numAnimatedComponents" not in r.found:
        raise r.fail("frame block before numAnimatedComponents; expected the header first")
    return r.numbers_in_block(r.found["numAnimatedComponents"][0], f"frame {k}")


def parse_anim(path, text=None) -> AnimFile:
    """Parse and validate a ``.md5anim`` (a FormatError with the line on any mistake)."""
    if text is None:
        path, text = read_text(path)
    r = _Reader(Path(path), text)
    found = r.sections({
        "commandline": lambda r, _: r.string("commandline"), "numFrames": lambda r, _: r.integer("numFrames", 1, None),
        "numJoints": lambda r, _: r.integer("numJoints", 0, None), "frameRate": _frame_rate,
        "numAnimatedComponents": lambda r, _: r.integer("numAnimatedComponents", 0, None),
        "hierarchy": lambda r, _: r.block("hierarchy", _hierarchy_entry),
        "bounds": lambda r, _: r.block("bounds", lambda r, k: [r.vector(3, f"minimum of bounds {k}"),
                                                               r.vector(3, f"maximum of bounds {k}")]),
        "baseframe": lambda r, _: r.block("baseframe", lambda r, k: r.vector(3, f"position of baseframe joint {k}")
                                          + r.vector(3, f"orientation of baseframe joint {k}")),
        "frame": _frame}, repeated=("frame",))
    for key in ("frameRate", "numAnimatedComponents", "hierarchy", "bounds", "baseframe"):
        if key not in found:
            raise r.fail(f"no {key!r} in the file; expected it before the frames", r.last_line)
    hierarchy, bounds, base = found["hierarchy"][0], found["bounds"][0], found["baseframe"][0]
    frames = found.get("frame", ([], 0))[0]
    r.counted(found, "numJoints", len(hierarchy), "joints in its 'hierarchy' block")
    r.counted(found, "numFrames", len(bounds), "entries in its 'bounds' block")
    r.counted(found, "numFrames", len(frames), "'frame' blocks")
    if len(base) != len(hierarchy):
        raise r.fail(f"the baseframe lists {len(base)} joints; expected {len(hierarchy)} (one per hierarchy joint)",
                     found["baseframe"][1])
    names, lines = [h[0] for h in hierarchy], [h[4] for h in hierarchy]
    parents = np.array([h[1] for h in hierarchy], dtype=np.int64)
    _check_parents(r.path, names, parents, lines)
    components = found["numAnimatedComponents"][0]
    for name, _, flags, start, line in hierarchy:
        if start + bin(flags).count("1") > components:
            raise r.fail(f"joint {name!r} animates {bin(flags).count('1')} components from startIndex {start}, past "
                         f"the {components} of numAnimatedComponents", line)
    base = np.array(base, dtype=np.float64).reshape(-1, 6)
    return AnimFile(r.path, found.get("commandline", ("",))[0], found["frameRate"][0], names, parents,
                    np.array([h[2] for h in hierarchy], dtype=np.int64),
                    np.array([h[3] for h in hierarchy], dtype=np.int64), lines, found["numJoints"][1],
                    np.array(bounds, dtype=np.float64).reshape(-1, 2, 3), base[:, :3], base[:, 3:],
                    np.array(frames, dtype=np.float64).reshape(len(frames), components))


def _clip(name: str, anim: AnimFile) -> Clip:
    pos, rot = anim.pose()
    times = np.arange(len(pos)) / anim.frame_rate
    tracks = {}
    for j, flags in enumerate(anim.flags):
        keys = slice(None) if flags & 0b000111 else slice(0, 1)
        tracks[(j, TRANSLATION)] = (times[keys], pos[keys, j], "LINEAR")
        keys = slice(None) if flags & 0b111000 else slice(0, 1)
        tracks[(j, ROTATION)] = (times[keys], rot[keys, j], "LINEAR")
    return Clip.from_tracks(name, len(anim.names), tracks, duration=(len(pos) - 1) / anim.frame_rate,
                            component_flags=anim.flags, frame_count=len(pos), flag_source="bits")


def _check_same_hierarchy(anim: AnimFile, names, parents, owner: Path):
    if len(anim.names) != len(names):
        raise FormatError(anim.path, f"the animation has {len(anim.names)} joints but {owner} has {len(names)}; "
                                     "expected the same skeleton", line=anim.num_joints_line)

    def describe(ns, ps, j):
        return f"{ns[j]!r} (parent {repr(ns[ps[j]]) if ps[j] >= 0 else 'none'})"

    for j in range(len(names)):
        if anim.names[j] != names[j] or anim.parents[j] != parents[j]:
            raise FormatError(anim.path, f"hierarchy does not match {owner}: joint {j} is "
                                         f"{describe(anim.names, anim.parents, j)} in {anim.path} but "
                                         f"{describe(names, parents, j)} in {owner}", line=anim.joint_lines[j])


def _anim_paths(owner: Path, anims):
    if anims is None:  # <stem>.md5anim and <stem>[_-.]*.md5anim beside the owner, any case
        stem = owner.stem.lower()
        found = [e for e in owner.parent.iterdir() if e.suffix.lower() == ".md5anim" and e != owner and e.is_file()
                 and (e.stem.lower() == stem or e.stem.lower()[:len(stem) + 1] in (stem + "_", stem + "-", stem + "."))]
        return sorted(found, key=lambda p: (p.stem.lower(), p.name))
    if isinstance(anims, (str, os.PathLike)):
        anims = [anims]
    try:
        items = list(anims)
    except TypeError:
        raise ApiError(f"anims must be None, a path or a list of paths; got {anims!r}") from None
    out = []
    for item in items:
        if not isinstance(item, (str, os.PathLike)):
            raise ApiError(f"anims must hold paths (str or os.PathLike); got {item!r}")
        p = Path(item)
        if not p.is_absolute() and not p.exists() and (owner.parent / p).exists():
            p = owner.parent / p  # a bare name is looked up beside the owner file too
        out.append(p)
    return out


def _load_clips(owner: Path, paths, names, parents, clips, metadata):
    for item in paths:
        anim = item if isinstance(item, AnimFile) else parse_anim(item)
        p = anim.path
        _check_same_hierarchy(anim, names, parents, owner)
        name = p.stem
        if name in clips:
            raise ApiError(f"two animations would both be called {name!r} ({metadata['anim_files'][name]} and {p}); "
                           "clip names are the md5anim file stems and must differ")
        clips[name] = _clip(name, anim)
        bounds = anim.bounds.astype(np.float32)
        bounds.setflags(write=False)
        metadata["bounds"][name] = bounds
        metadata["frame_rate"][name] = anim.frame_rate
        metadata["anim_files"][name] = str(p)


def _find_texture(folder: Path, shader: str):
    """The image beside the mesh for a shader: its basename as written, then with an image extension."""
    base = shader.replace("\\", "/").rsplit("/", 1)[-1]
    stem = base.rsplit(".", 1)[0]
    names = [base] + [base + e for e in TEXTURE_EXTENSIONS] + [stem + e for e in TEXTURE_EXTENSIONS]
    try:
        listing = {n.lower(): n for n in os.listdir(folder)} if base else {}
    except OSError:
        return None
    for name in names:  # exact spelling first, then any case (Doom 3 paths are case-insensitive)
        for found in (name, listing.get(name.lower())):
            if found and (folder / found).is_file():
                return folder / found
    return None


def _material(folder: Path, shader: str, name: str) -> Material:
    found = _find_texture(folder, shader)
    texture = None
    if found is not None:
        texture = Texture(name=found.name, mime_type=_MIME.get(found.suffix.lower(), ""), path=str(found))
    return Material(name=shader or name, texture=texture)


def _skeleton_from_mesh(mf: MeshFile):
    """Skeleton whose rest pose is the md5mesh bind pose, and the bind world matrices ``(J, 4, 4)``."""
    q = quat_normalize(md5_quaternion(mf.orientations))
    p = mf.positions
    world = compose_trs(p, q, np.ones_like(p))
    parent = np.where(mf.parents < 0, 0, mf.parents)
    root = (mf.parents < 0)[:, None]
    conj = q[parent] * np.array([-1.0, -1.0, -1.0, 1.0])
    local_q = np.where(root, q, quat_multiply(conj, q))
    local_t = np.where(root, p, np.einsum("jki,jk->ji", quat_to_matrix(q[parent]), p - p[parent]))
    skeleton = Skeleton(mf.names, mf.parents, local_t, local_q, np.ones_like(p), inverse_bind=np.linalg.inv(world))
    return skeleton, world


def _skinned_mesh(mf: MeshFile, world: np.ndarray):
    """Every non-empty block as a primitive, bind vertices from the weights, palette = the joints."""
    blocks = [b for b in mf.meshes if len(b.uvs) and len(b.triangles)]
    width = max(int(b.weight_count.max()) for b in blocks)
    rotation, origin = world[:, :3, :3], world[:, :3, 3]
    materials, prims, parts, start = {}, [], [], 0
    for b in blocks:
        mask = np.arange(width) < b.weight_count[:, None]
        index = np.where(mask, b.weight_start[:, None] + np.arange(width), 0)
        joint = np.where(mask, b.weight_joint[index], 0)
        bias = np.where(mask, b.weight_bias[index], 0.0)
        points = origin[joint] + np.einsum("vkij,vkj->vki", rotation[joint], b.weight_pos[index])
        verts = np.sum(bias[..., None] * points, axis=1)
        tris = b.triangles[:, [0, 2, 1]]  # Doom 3 front faces are clockwise, ours counter-clockwise (as assimp)
        name = b.shader.replace("\\", "/").rsplit("/", 1)[-1] or f"mesh_{b.index}"
        if b.shader not in materials:
            materials[b.shader] = _material(mf.path.parent, b.shader, name)
        prims.append(Primitive(name, start, len(verts), tris, materials[b.shader]))
        parts.append((verts, vertex_normals(verts, tris), b.uvs, joint, bias))
        start += len(verts)
    positions, normals, uvs, joints, weights = (np.concatenate(c) for c in zip(*parts))
    mesh = SkinnedMesh(positions=positions, normals=normals, influence_joints=joints, influence_weights=weights,
                       palette_joints=np.arange(len(mf.names)), palette_inverse_bind=np.linalg.inv(world),
                       primitives=tuple(prims), uvs=uvs)
    return mesh, tuple(b.index for b in blocks)


def load(path: str | os.PathLike, *, anims=None, **options) -> Model:
    """Load a ``.md5mesh`` (with its animations) or a lone ``.md5anim`` (skeleton + bone mesh).

    Parameters
    ----------
    anims : None, path or list of paths
        For a mesh: None finds every ``.md5anim`` beside it whose stem is the mesh stem or starts
        with it followed by ``_``, ``-`` or ``.`` (case-insensitive, sorted); a path or list loads
        exactly those; ``()`` loads none. For an anim: further animations of the same skeleton.

    Joints keep the file order; clips are named after the anim file stems. Bind vertices are
    ``sum bias * (jointPos + jointQuat.rotate(weightPos))``; triangles are turned
    counter-clockwise. Raises FormatError (file, line, what was found and expected) on any
    malformed input.
    """
    if options:
        raise ApiError(f"md5 loader: unknown option(s) {', '.join(sorted(options))}; it accepts anims=")
    path, text = read_text(path)
    metadata = {"format": "md5", "version": 10, "bounds": {}, "frame_rate": {}, "anim_files": {}}
    clips = {}
    if path.suffix.lower() == ".md5anim":
        anim = parse_anim(path, text)
        skeleton = Skeleton(anim.names, anim.parents, anim.base_pos, md5_quaternion(anim.base_orient),
                            np.ones_like(anim.base_pos))
        extra = [p for p in _anim_paths(path, () if anims is None else anims) if Path(p) != path]
        metadata["commandline"] = anim.commandline
        _load_clips(path, [anim], anim.names, anim.parents, clips, metadata)
        _load_clips(path, extra, anim.names, anim.parents, clips, metadata)
        mesh = bone_mesh(skeleton)
    else:
        mf = parse_mesh(path, text)
        skeleton, world = _skeleton_from_mesh(mf)
        if any(len(b.uvs) and len(b.triangles) for b in mf.meshes):
            mesh, blocks = _skinned_mesh(mf, world)
        else:
            mesh, blocks = bone_mesh(skeleton), ()
        metadata["commandline"] = mf.commandline
        metadata["mesh_blocks"] = blocks
        _load_clips(path, _anim_paths(path, anims), mf.names, mf.parents, clips, metadata)
    return Model(name=path.stem, skeleton=skeleton, mesh=mesh, clips=clips, units="file units", up_axis="+Z",
                 source=str(path), metadata=metadata)

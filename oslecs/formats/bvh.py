"""BVH (Biovision Hierarchy) motion-capture loader: skeleton, one clip, procedural bone mesh.

Position channels: the format does not say whether they add to a joint's OFFSET or replace it,
and files do both. A file whose inner joints have position channels that repeat their OFFSETs
(Bandai Namco, Perception Neuron, Rigify exports) writes each joint's whole local translation:
its channels replace the OFFSETs, the root's included. Where only the root has them, they
replace a non-zero root OFFSET when they hold it (within 10%) on every axis that does not travel
over the clip (pymo's hips height), else they add to it (the Reallusion files' offsets from the
hips' rest height).
``metadata["position_channels"]`` says which reading was used (``"add"`` or ``"replace"``).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from itertools import chain

import numpy as np

from ..errors import ApiError, FormatError, FormatWarning
from ..limits import MAX_MAGNITUDE
from ..model import ROTATION, TRANSLATION, Clip, Model, Skeleton
from ..procedural import bone_mesh
from ..transforms import quat_from_euler
from . import read_text, storable

_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_CHANNELS = {
    "xposition": ("P", 0), "yposition": ("P", 1), "zposition": ("P", 2),
    "xrotation": ("R", 0), "yrotation": ("R", 1), "zrotation": ("R", 2),
}
_KEYWORDS = {"ROOT", "JOINT", "END", "OFFSET", "CHANNELS", "{", "}", "MOTION", "HIERARCHY"}
_FRAMES = re.compile(r"^\s*Frames\s*:\s*(.*?)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(.*?)\s*$", re.IGNORECASE)


def _show(tok):
    return "end of file" if tok is None else repr(tok)


class _Joint:
    __slots__ = ("name", "parent", "line", "offset", "channels", "end_site")

    def __init__(self, name, parent, line, end_site=False):
        self.name, self.parent, self.line, self.end_site = name, parent, line, end_site
        self.offset = None
        self.channels = []


class _Hierarchy:
    """Recursive-descent parser over ``(token, line)`` pairs of the HIERARCHY section."""

    def __init__(self, path, tokens, eof_line):
        self.path, self.tokens, self.eof_line, self.pos = path, tokens, eof_line, 0
        self.joints = []

    def error(self, message, line=None):
        return FormatError(self.path, message, line=self.eof_line if line is None else line)

    def peek(self):
        return self.tokens[self.pos] if self.pos < len(self.tokens) else (None, self.eof_line)

    def next(self):
        tok = self.peek()
        self.pos += 1
        return tok

    def parse(self):
        tok, line = self.next()
        if tok is None or tok.upper() != "HIERARCHY":
            raise self.error(f"expected 'HIERARCHY' at the start of a BVH file, got {_show(tok)}", line)
        tok, line = self.peek()
        if tok is None or tok.upper() != "ROOT":
            raise self.error(f"expected 'ROOT' after HIERARCHY, got {_show(tok)}", line)
        while True:
            tok, line = self.peek()
            if tok is not None and tok.upper() == "ROOT":
                self.next()
                self.joint(-1, line, end_site=False)
            elif tok is None:
                raise self.error("missing MOTION section: the file ends after the hierarchy "
                                 "(expected 'MOTION', 'Frames: N', 'Frame Time: T' and frame lines)")
            elif tok.upper() == "MOTION":
                return self.joints
            elif tok == "}":
                raise self.error("unbalanced braces: '}' without a matching '{'", line)
            else:
                raise self.error(f"expected 'ROOT' or 'MOTION' after a joint hierarchy, got {tok!r}", line)

    def name(self, kw_line):
        parts = []
        while True:
            tok, line = self.peek()
            if tok is None or line != kw_line or tok in ("{", "}"):
                break
            parts.append(tok)
            self.next()
        if not parts:
            raise self.error("expected a joint name after ROOT/JOINT", kw_line)
        return " ".join(parts)

    def joint(self, parent, kw_line, end_site):
        if end_site:
            base = self.joints[parent].name + "_EndSite"
            taken = {j.name for j in self.joints if j.parent == parent and j.end_site}
            name, k = base, 0
            while name in taken:
                k += 1
                name = f"{base}{k}"
        else:
            name = self.name(kw_line)
        what = f"End Site of joint {self.joints[parent].name!r}" if end_site else f"joint {name!r}"
        j = _Joint(name, parent, kw_line, end_site)
        index = len(self.joints)
        self.joints.append(j)
        tok, line = self.next()
        if tok != "{":
            raise self.error(f"expected '{{' to open {what}, got {_show(tok)}", line)
        open_line = line
        while True:
            tok, line = self.next()
            up = tok.upper() if tok is not None else None
            if up == "OFFSET":
                if j.offset is not None:
                    raise self.error(f"{what} has a second OFFSET", line)
                j.offset = [self.number("OFFSET") for _ in range(3)]
            elif up == "CHANNELS":
                if end_site:
                    raise self.error(f"{what}: an End Site has no CHANNELS, expected OFFSET or '}}'", line)
                if j.channels:
                    raise self.error(f"{what} has a second CHANNELS line", line)
                j.channels = self.channels(what, line)
            elif up in ("JOINT", "END") and not end_site:
                if j.offset is None:
                    raise self.error(f"expected OFFSET in {what} before its children, got {tok!r}", line)
                if up == "END":
                    nxt = self.peek()[0]
                    if nxt is not None and nxt.upper() == "SITE":
                        self.next()
                    self.joint(index, line, end_site=True)
                else:
                    self.joint(index, line, end_site=False)
            elif tok == "}":
                if j.offset is None:
                    raise self.error(f"{what} has no OFFSET (expected 'OFFSET x y z')", line)
                return
            elif tok is None or up in ("MOTION", "ROOT"):
                raise self.error(f"unbalanced braces: expected '}}' to close {what} (opened on line "
                                 f"{open_line}), got {_show(tok)}", line)
            else:
                allowed = "OFFSET or '}'" if end_site else "OFFSET, CHANNELS, JOINT, End Site or '}'"
                raise self.error(f"expected {allowed} in {what}, got {tok!r}", line)

    def number(self, label):
        tok, line = self.next()
        try:
            value = float(tok)
        except (TypeError, ValueError):
            value = None
        if value is None or "_" in tok:
            raise self.error(f"expected a number for {label}, got {_show(tok)}", line)
        if not storable(value):
            raise self.error(f"expected a finite number for {label} (|x| <= 1e15), got {tok!r}", line)
        return value

    def channels(self, what, kw_line):
        tok, line = self.next()
        if tok is None or not tok.isdecimal():
            raise self.error(f"expected the channel count after CHANNELS, got {_show(tok)}", line)
        n = int(tok)
        out = []
        for i in range(n):
            tok, line = self.peek()
            key = _CHANNELS.get(tok.lower()) if tok is not None else None
            if key is None:
                if tok is None or tok.upper() in _KEYWORDS:
                    raise self.error(f"CHANNELS count mismatch in {what}: it says {n} channels but "
                                     f"only {i} channel names follow (got {_show(tok)})", kw_line)
                raise self.error(f"unknown channel {tok!r} in {what}; expected one of Xposition, "
                                 "Yposition, Zposition, Xrotation, Yrotation, Zrotation", line)
            if key in out:
                raise self.error(f"channel {tok!r} appears twice in {what}", line)
            out.append(key)
            self.next()
        tok, line = self.peek()
        if tok is not None and tok.lower() in _CHANNELS:
            raise self.error(f"CHANNELS count mismatch in {what}: it says {n} channels but more "
                             f"names follow ({tok!r})", kw_line)
        return out


def _header_value(path, lines, i, pattern, label):
    """Skip blank lines from index ``i``; match ``pattern``; return (value text, line index)."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise FormatError(path, f"expected '{label}', got end of file", line=len(lines))
    m = pattern.match(lines[i])
    if m is None:
        raise FormatError(path, f"expected '{label}', got {lines[i].strip()[:60]!r}", line=i + 1)
    return m.group(1), i


def _parse_frames(path, frame_lines, columns, lineno_of):
    """(F, columns) float64 from the frame lines, with the line number of any bad value."""
    split = [s.split() for s in frame_lines]
    for k, toks in enumerate(split):
        if len(toks) != columns:
            raise FormatError(path, f"expected {columns} value{'s' * (columns != 1)} on a frame line "
                                    f"(one per channel), got {len(toks)}", line=lineno_of(k))
    flat = list(chain.from_iterable(split))
    try:
        values = np.array(list(map(float, flat)), dtype=np.float64)
        ok = not any("_" in s for s in frame_lines)
    except ValueError:
        ok = False
    if not ok:
        for k, toks in enumerate(split):
            for c, s in enumerate(toks):
                try:
                    float(s)
                    good = "_" not in s
                except ValueError:
                    good = False
                if not good:
                    raise FormatError(path, f"expected a number for channel value {c + 1} of the "
                                            f"frame, got {s!r}", line=lineno_of(k))
    values = values.reshape(len(frame_lines), columns)
    bad = ~(np.abs(values) <= MAX_MAGNITUDE)  # nan, inf, and numbers beyond MAX_MAGNITUDE
    if bad.any():
        k, c = (int(x) for x in np.argwhere(bad)[0])
        raise FormatError(path, f"channel value {c + 1} of the frame is {split[k][c]!r}; expected a "
                                "finite number (|x| <= 1e15)", line=lineno_of(k))
    return values


def _continuous(q):
    """Flip quaternion signs so consecutive keys lie in the same hemisphere (same rotations)."""
    if len(q) > 1:
        dots = np.einsum("ij,ij->i", q[1:], q[:-1])
        sign = np.cumprod(np.where(dots < 0, -1.0, 1.0))
        q[1:] *= sign[:, None]
    return q


def load(path: str | os.PathLike, **options) -> Model:
    """Load a ``.bvh`` file as a :class:`~oslecs.Model` with one clip named after the file stem.

    Position channels add to the joint's OFFSET; rotation channels multiply in the order written
    (intrinsic, column vectors). End Sites become leaf joints named ``<parent>_EndSite``.
    Raises :class:`~oslecs.FormatError` naming the file and line for malformed input.
    """
    if options:
        raise ApiError(f"the BVH loader takes no options, got {', '.join(sorted(options))}")
    path, text = read_text(path)
    lines = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").split("\n")

    # Hierarchy tokens, up to and including the MOTION keyword at the start of a line.
    tokens = []
    motion_at = None
    for i, line in enumerate(lines):
        toks = _TOKEN.findall(line)
        if toks and toks[0].upper() == "MOTION":
            tokens.append((toks[0], i + 1))
            if len(toks) > 1:
                raise FormatError(path, f"expected nothing after MOTION on its line, got {toks[1]!r}", line=i + 1)
            motion_at = i
            break
        tokens.extend((t, i + 1) for t in toks)
    joints = _Hierarchy(path, tokens, len(lines)).parse()

    frames_text, i = _header_value(path, lines, motion_at + 1, _FRAMES, "Frames: N")
    frames_line = i + 1
    if not re.fullmatch(r"\+?\d+", frames_text):
        raise FormatError(path, f"expected a non-negative whole number of frames after 'Frames:', "
                                f"got {frames_text!r}", line=frames_line)
    n = int(frames_text)
    ft_text, i = _header_value(path, lines, i + 1, _FRAME_TIME, "Frame Time: seconds")
    try:
        frame_time = float(ft_text)
    except ValueError:
        frame_time = None
    if frame_time is None or "_" in ft_text or not math.isfinite(frame_time) or not 0 <= frame_time <= 3600 \
            or (frame_time < 1e-6 and n > 1):
        need = "seconds from 0.000001 to 3600" if n > 1 else "seconds from 0 to 3600"
        raise FormatError(path, f"expected {need} after 'Frame Time:', got {ft_text!r}", line=i + 1)

    # Frame lines: the non-blank lines that follow; parse only those that exist, then compare.
    first = i + 1
    kept, numbers = [], []
    for k in range(first, len(lines)):
        if lines[k].strip():
            if len(kept) < n:
                kept.append(lines[k])
                numbers.append(k + 1)
            else:
                extra = sum(1 for s in lines[k:] if s.strip())
                warnings.warn(FormatWarning(
                    f"{path}: 'Frames: {n}' on line {frames_line} but the file holds {n + extra} frame "
                    f"lines; reading the first {n} and ignoring the {extra} after them"), stacklevel=2)
                break
    columns = sum(len(j.channels) for j in joints)
    if columns == 0 and not kept:
        data = np.zeros((n, 0))
    else:
        data = _parse_frames(path, kept, columns, numbers.__getitem__)
        if len(kept) < n:
            last = numbers[-1] if numbers else first
            raise FormatError(path, f"the file ends after {len(kept)} frame lines, expected {n} "
                                    f"('Frames: {n}' on line {frames_line}); is it truncated?",
                              line=min(last + 1, len(lines)))

    # Skeleton and clip.
    nj = len(joints)
    offsets = np.array([j.offset for j in joints], dtype=np.float64).reshape(nj, 3)
    skeleton = Skeleton(
        names=[j.name for j in joints],
        parents=[j.parent for j in joints],
        rest_translation=offsets,
        rest_rotation=np.tile([0.0, 0.0, 0.0, 1.0], (nj, 1)),
        rest_scale=np.ones((nj, 3)),
    )
    times = np.arange(n, dtype=np.float64) * frame_time if columns else None  # no tracks without channels
    replace = _channels_replace_offsets(joints, offsets, data)
    tracks = {}
    flags = np.zeros(nj, np.uint16)
    col = 0
    for index, j in enumerate(joints):
        cols = {key: col + c for c, key in enumerate(j.channels)}
        col += len(j.channels)
        pos = [(axis, cols[("P", axis)]) for axis in range(3) if ("P", axis) in cols]
        rot = [(axis, c) for (kind, axis), c in cols.items() if kind == "R"]
        for axis, _ in pos:
            flags[index] |= 1 << axis
        for axis, _ in rot:
            flags[index] |= 1 << (3 + axis)
        if pos:
            t = np.tile(offsets[index], (n, 1))
            for axis, c in pos:
                t[:, axis] = data[:, c] if replace else t[:, axis] + data[:, c]
            tracks[(index, TRANSLATION)] = (times, t, "LINEAR")
        if rot:
            order = "".join("XYZ"[axis] for axis, _ in rot)
            q = quat_from_euler(data[:, [c for _, c in rot]], order)
            tracks[(index, ROTATION)] = (times, _continuous(q), "LINEAR")
    try:
        clip = Clip.from_tracks(path.stem, nj, tracks, duration=(n - 1) * frame_time if n > 1 else 0.0,
                                component_flags=flags, frame_count=n, flag_source="channels")
    except ValueError as exc:
        raise FormatError(path, f"cannot build the clip: {exc}") from None
    return Model(
        name=path.stem,
        skeleton=skeleton,
        mesh=bone_mesh(skeleton),
        clips={clip.name: clip},
        units="file units",
        up_axis="+Y",
        source=str(path),
        metadata={"frame_time": frame_time, "frames": n, "format": "bvh",
                  "position_channels": "replace" if replace else "add"},
    )


def _position_columns(joints):
    """Per joint with position channels: ``(index, axes, data columns)``."""
    out, col = [], 0
    for index, j in enumerate(joints):
        cols = [(axis, col + c) for c, (kind, axis) in enumerate(j.channels) if kind == "P"]
        col += len(j.channels)
        if cols:
            out.append((index, [a for a, _ in cols], [c for _, c in cols]))
    return out


def _channels_replace_offsets(joints, offsets, data) -> bool:
    """Whether the file's position channels hold whole local translations (see the module doc)."""
    if not len(data):
        return False
    repeat = total = 0
    root_holds = False
    for index, axes, cols in _position_columns(joints):
        off = offsets[index, axes]
        median = np.median(data[:, cols], axis=0)
        if joints[index].parent >= 0:
            size = np.linalg.norm(off)
            if size > 0:
                total += 1
                repeat += np.linalg.norm(median - off) < 0.2 * size
        else:  # the axes that do not travel over the clip must all hold their OFFSET
            steady = (np.abs(off) > 0) & (np.ptp(data[:, cols], axis=0) < 0.5 * np.abs(off))
            holds = np.abs(median - off) < 0.1 * np.abs(off)
            root_holds |= bool(steady.any() and np.all(holds[steady]))
    return repeat > total / 2 if total else root_holds

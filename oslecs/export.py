"""Saving clips (retargeted ones above all) so they need not be recomputed: BVH and glTF.

- :func:`save_bvh` writes a BVH of the model's skeleton: every joint's OFFSET is its rest
  position relative to its parent's in world axes (BVH has no rest rotations, so a joint's BVH
  frame is the world frame at rest), ``Zrotation Yrotation Xrotation`` channels on every joint,
  position channels on the roots and on joints whose translation the clip animates. Joints named
  ``<parent>_EndSite`` without tracks become End Sites again. Loaded back with
  :func:`oslecs.load`, the joints' world positions match the clip's, frame by frame, and each
  joint's world rotation equals the clip's times the inverse of its rest world rotation.
- :func:`save_gltf_animation` copies a ``.glb`` and appends the clip as one more animation,
  track for track (same key times, values and interpolation), addressed to the nodes the model
  was loaded from.

Both write a temporary file beside the output and rename it when complete.
"""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path

import numpy as np

from .errors import ApiError, FormatError
from .model import CUBICSPLINE, ROTATION, SCALE, STEP, TRANSLATION, Clip, Model


def _atomic_write(path: Path, data: bytes) -> None:
    from .video import partial_path, remove_stale_partials

    remove_stale_partials(path.parent)
    tmp = partial_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


def _check(model, clip, what):
    if not isinstance(model, Model):
        raise ApiError(f"{what}: expected an oslecs.Model, got {type(model).__name__}")
    if isinstance(clip, str):
        clip = model.clip(clip) if clip in model.clips else None
        if clip is None:
            raise ApiError(f"{what}: model {model.name!r} has no such clip; its clips: {', '.join(model.clips)}")
    if not isinstance(clip, Clip):
        raise ApiError(f"{what}: expected a Clip or a clip name, got {type(clip).__name__}")
    if clip.num_joints != model.skeleton.num_joints:
        raise ApiError(f"{what}: clip {clip.name!r} has {clip.num_joints} joints, the model {model.skeleton.num_joints}")
    return clip


def _euler_zyx(r: np.ndarray) -> np.ndarray:
    """Degrees ``(F, 3)`` (z, y, x) with ``R = Rz Ry Rx``, unwrapped over frames."""
    y = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    z = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    x = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    gimbal = np.abs(r[:, 2, 0]) > 1 - 1e-9
    if np.any(gimbal):  # y = +-90 degrees: put everything into z
        z = np.where(gimbal, np.arctan2(-r[:, 0, 1], r[:, 1, 1]), z)
        x = np.where(gimbal, 0.0, x)
    return np.degrees(np.unwrap(np.stack([z, y, x], axis=1), axis=0))


def _bvh_name(name: str, j: int) -> str:
    s = re.sub(r"\s+", " ", re.sub(r"[{}]", "_", str(name))).strip()
    return s or f"joint{j}"


def save_bvh(model: Model, clip: Clip, path: str | os.PathLike, *, fps: float | None = None) -> Path:
    """Write ``clip`` (a Clip of ``model`` or a clip name) as a BVH of ``model``'s skeleton.

    Frames are the clip's key times when they are evenly spaced, else ``fps`` (default 30)
    samples per second. Returns the path written.
    """
    from .model import with_clip
    from .retarget import _key_times
    from .retarget_math import _rotations
    from .table import sample_world

    clip = _check(model, clip, "save_bvh")
    path = Path(path)
    sk = model.skeleton
    times = _key_times(clip, fps)
    if fps is None and len(times) > 2 and not np.allclose(np.diff(times), times[1] - times[0], rtol=1e-3, atol=1e-6):
        times = _key_times(clip, 30.0)
    frame_time = float(times[1] - times[0]) if len(times) > 1 else (1.0 / fps if fps else 1.0 / 30)
    world = sample_world(with_clip(model, clip), clip.name, times)
    rest = sk.rest_world
    bvh_rot = _rotations(world) @ np.swapaxes(_rotations(rest), -1, -2)[None]  # world-aligned frames
    pos = world[:, :, :3, 3]
    p0 = rest[:, :3, 3]
    parents = sk.parents
    children = [[] for _ in range(sk.num_joints)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    moving = {j for j in range(sk.num_joints) if clip.track(j, TRANSLATION) is not None}
    end_site = [sk.names[j].endswith("_EndSite") and not children[j] and not clip.component_flags[j]
                and parents[j] >= 0 for j in range(sk.num_joints)]
    columns = []
    lines = ["HIERARCHY"]

    def write(j, depth):
        ind = "  " * depth
        offset = p0[j] if parents[j] < 0 else p0[j] - p0[parents[j]]
        off = " ".join(f"{v:.6f}" for v in offset)
        if end_site[j]:
            lines.extend([f"{ind}End Site", f"{ind}{{", f"{ind}  OFFSET {off}", f"{ind}}}"])
            return
        kw = "ROOT" if parents[j] < 0 else "JOINT"
        lines.extend([f"{ind}{kw} {_bvh_name(sk.names[j], j)}", f"{ind}{{", f"{ind}  OFFSET {off}"])
        if parents[j] < 0 or j in moving:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
            p = parents[j]
            if p < 0:
                rel = pos[:, j] - offset
                local = bvh_rot[:, j]
            else:
                rel = np.einsum("fba,fb->fa", bvh_rot[:, p], pos[:, j] - pos[:, p]) - offset
                local = np.swapaxes(bvh_rot[:, p], -1, -2) @ bvh_rot[:, j]
            columns.append(rel)
        else:
            lines.append(f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation")
            p = parents[j]
            local = np.swapaxes(bvh_rot[:, p], -1, -2) @ bvh_rot[:, j]
        columns.append(_euler_zyx(local))
        for c in children[j]:
            write(c, depth + 1)
        lines.append(f"{ind}}}")

    for j in range(sk.num_joints):
        if parents[j] < 0:
            write(j, 0)
    data = np.concatenate(columns, axis=1) if columns else np.zeros((len(times), 0))
    lines += ["MOTION", f"Frames: {len(times)}", f"Frame Time: {frame_time:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    _atomic_write(path, ("\n".join(lines) + "\n").encode("ascii", errors="replace"))
    return path


# -- glTF -------------------------------------------------------------------------------------------

_INTERP_NAMES = {STEP: "STEP", 1: "LINEAR", CUBICSPLINE: "CUBICSPLINE"}
_PATHS = {TRANSLATION: "translation", ROTATION: "rotation", SCALE: "scale"}


def _read_glb(path: Path):
    data = path.read_bytes()
    if len(data) < 20 or data[:4] != b"glTF":
        raise FormatError(path, "not a binary glTF file (.glb); save_gltf_animation copies a .glb")
    _, _, length = struct.unpack_from("<III", data, 0)
    pos, doc, binary = 12, None, b""
    while pos + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, pos)
        chunk = data[pos + 8:pos + 8 + size]
        if kind == 0x4E4F534A:
            doc = json.loads(chunk.decode("utf-8"))
        elif kind == 0x004E4942:
            binary = bytes(chunk)
        pos += 8 + size
    if doc is None:
        raise FormatError(path, "GLB without a JSON chunk")
    return doc, binary


def save_gltf_animation(model: Model, clip: Clip, path: str | os.PathLike) -> Path:
    """Copy the ``.glb`` ``model`` was loaded from to ``path``, with ``clip`` appended as an animation.

    Raises ApiError when the model did not come from a ``.glb`` file.
    """
    clip = _check(model, clip, "save_gltf_animation")
    node_of_joint = model.metadata.get("node_of_joint")
    src = Path(model.source) if model.source else None
    if model.metadata.get("format") != "gltf" or node_of_joint is None or src is None or src.suffix.lower() != ".glb":
        raise ApiError(f"save_gltf_animation: model {model.name!r} was not loaded from a .glb file; save it as "
                       "BVH instead (save_bvh)")
    if not src.is_file():
        raise ApiError(f"save_gltf_animation: the model's source file {src} is gone")
    doc, binary = _read_glb(src)
    if clip.name in [a.get("name") for a in doc.get("animations", [])]:
        raise ApiError(f"save_gltf_animation: {src.name} already has an animation named {clip.name!r}")
    blob = bytearray(binary)
    buffers = doc.setdefault("buffers", [])
    if not buffers or "uri" in buffers[0]:
        buffers.insert(0, {"byteLength": 0})
        for bv in doc.get("bufferViews", []):
            bv["buffer"] = bv.get("buffer", 0) + 1
        blob = bytearray()
    views, accessors = doc.setdefault("bufferViews", []), doc.setdefault("accessors", [])

    def add(values: np.ndarray, kind: str, minmax: bool = False) -> int:
        while len(blob) % 4:
            blob.append(0)
        raw = np.ascontiguousarray(values, dtype="<f4").tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw)})
        blob.extend(raw)
        acc = {"bufferView": len(views) - 1, "componentType": 5126, "count": int(values.shape[0]), "type": kind}
        if minmax:
            acc["min"] = [float(values.min())]
            acc["max"] = [float(values.max())]
        accessors.append(acc)
        return len(accessors) - 1

    samplers, channels = [], []
    for j in range(clip.num_joints):
        for channel in (TRANSLATION, ROTATION, SCALE):
            tr = clip.track(j, channel)
            if tr is None:
                continue
            times, values, interp = tr
            t_acc = add(np.asarray(times, np.float32), "SCALAR", minmax=True)
            v_acc = add(np.asarray(values, np.float32), "VEC4" if channel == ROTATION else "VEC3")
            samplers.append({"input": t_acc, "output": v_acc, "interpolation": _INTERP_NAMES[int(interp)]})
            channels.append({"sampler": len(samplers) - 1,
                             "target": {"node": int(node_of_joint[j]), "path": _PATHS[channel]}})
    if not channels:
        raise ApiError(f"save_gltf_animation: clip {clip.name!r} has no tracks")
    doc.setdefault("animations", []).append({"name": clip.name, "samplers": samplers, "channels": channels})
    while len(blob) % 4:
        blob.append(0)
    buffers[0]["byteLength"] = len(blob)
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    out = bytearray()
    out += struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(text) + 8 + len(blob))
    out += struct.pack("<II", len(text), 0x4E4F534A) + text
    out += struct.pack("<II", len(blob), 0x004E4942) + bytes(blob)
    path = Path(path)
    _atomic_write(path, bytes(out))
    return path

"""A retarget seen: the source's skeleton beside the retargeted character, rendered to a video.

:func:`preview` builds a two-group scene in memory (the source drawn with its bone mesh, the
target playing the retargeted clip), both figures as tall as each other and stood up from their
own up axes, side by side across their direction of travel, and renders it with the scene
renderer from a camera three-quarters in front that travels with the pair (the midpoint of the
two figures, smoothed over a second) and keeps both in view.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import ApiError
from .model import Clip, Model

if TYPE_CHECKING:
    from .jointmap import JointMap

#: Both figures are drawn this tall (metres), unless the target is in metres and of a person's size.
HEIGHT_M = 1.8
#: A preview longer than this (seconds) shows the clip's beginning.
MAX_SECONDS = 60.0
_AXES = {"+X": (1, 0, 0), "-X": (-1, 0, 0), "+Y": (0, 1, 0), "-Y": (0, -1, 0), "+Z": (0, 0, 1), "-Z": (0, 0, -1)}


def _up_name(profile) -> str:
    up = np.asarray(profile.up, np.float64)
    return max(_AXES, key=lambda k: float(np.dot(_AXES[k], up)))


def _height(model: Model, profile) -> float:
    """The model's height at rest along its up axis: its mesh's, else its joints'."""
    from .world import World

    up = np.asarray(profile.up, np.float64)
    points = model.skeleton.rest_world[:, :3, 3]
    if model.mesh.num_vertices:
        world = World()
        world.spawn(model, 1)
        world.step(0.0)
        points = world.vertices(model)[0].astype(np.float64)
    return float(np.ptp(points @ up))


def _document(source_clip: str, result: Clip, scales, ups, places, camera, size, fps, seconds, out) -> dict:
    return {
        "scene": {"name": "retarget preview"},
        "models": {"source": {"path": "procedural:humanoid", "scale": scales[0], "up": ups[0],
                              "tint": [0.55, 0.7, 1.0]},
                   "target": {"path": "procedural:humanoid", "scale": scales[1], "up": ups[1]}},
        "crowd": [{"model": "source", "clip": source_clip, "mode": "loop",
                   "placement": {"kind": "list", "positions": [list(places[0])]}},
                  {"model": "target", "clip": result.name, "mode": "loop",
                   "placement": {"kind": "list", "positions": [list(places[1])]}}],
        "camera": camera,
        "output": {"path": str(out), "resolution": [float(size[0]), float(size[1])], "fps": float(fps),
                   "duration": float(seconds)},
    }


def _scene(doc, source: Model, target: Model):
    from .scene import Scene
    from .scene_schema import SCENE
    from .schema import validate

    problems = []
    data = validate(doc, SCENE, "", problems)
    if problems:  # built here, so a problem is ours, not the user's
        raise ApiError(f"preview: internal scene problem: {problems[0]}")
    return Scene(path=Path("retarget-preview.toml"), data=data, models={"source": source, "target": target},
                 model_paths={"source": str(source.source), "target": str(target.source)})


def _positions(scene, fps, frames, every=3) -> tuple:
    """``(source, target)``: world positions ``(F, V, 3)`` of the two figures' vertices (joints for
    a model without a mesh) in every ``every``-th frame of the preview, and the target's joints
    ``(F, J, 3)`` (the same frames)."""
    from .runner import build

    run = build(scene)
    world = run.world
    out, joints = ([], []), []
    for f in range(frames):
        world.step(1.0 / fps if f else 0.0)
        if f % every:
            continue
        for k, g in enumerate(run.groups):
            m = world.joint_world_matrices(g.model)[0, :, :3, 3].astype(np.float64)
            out[k].append(world.vertices(g.model)[0].astype(np.float64) if g.model.mesh.num_vertices else m)
            if k == 1:
                joints.append(m)
    return np.asarray(out[0]), np.asarray(out[1]), np.asarray(joints)


def _facing(positions, roles) -> np.ndarray:
    """The horizontal direction a figure faces on average (from its hip joints), unit."""
    up = np.array([0.0, 1.0, 0.0])
    left, right = roles.get("left_upper_leg"), roles.get("right_upper_leg")
    if left is None or right is None:
        return np.array([0.0, 0.0, 1.0])
    f = np.cross(positions[:, left] - positions[:, right], up).mean(axis=0)
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def preview(source: Model, clip_name: str, target: Model, result: Clip, out: str | os.PathLike, *,
            joint_map: JointMap | dict | None = None, size: tuple[int, int] = (960, 540),
            fps: float = 30.0, seconds: float | None = None) -> dict:
    """Render ``source``'s clip ``clip_name`` (its skeleton) beside ``target`` playing ``result``
    (from :func:`oslecs.retarget.retarget`) to ``out`` (.mp4, .gif or a folder of PNGs).

    ``joint_map``: the JointMap the retarget used (its profiles give each figure's up and
    facing; default: :func:`~oslecs.jointmap.auto_map`'s). ``seconds``: how long (default: the
    clip, at most :data:`MAX_SECONDS`). Returns ``{"output", "frames", "seconds"}``."""
    from .camera import Camera
    from .jointmap import auto_map
    from .render import Renderer
    from .retarget import with_clip
    from .runner import build
    from .video import open_writer

    if clip_name not in source.clips:
        raise ApiError(f"preview: {source.name!r} has no clip {clip_name!r}")
    length = float(source.clips[clip_name].duration) if seconds is None else float(seconds)
    length = min(length if length > 0 else 1.0, MAX_SECONDS)
    jm = joint_map if joint_map is not None else auto_map(source, target, source_clip=clip_name)
    sp, tp = jm.source_profile, jm.target_profile
    ht, hs = _height(target, tp) or 1.0, _height(source, sp) or 1.0
    st = 1.0 if target.units == "m" and 0.5 < ht < 3.0 else HEIGHT_M / ht
    ss = ht * st / hs  # the source as tall as the target
    scales, ups = (ss, st), (_up_name(sp), _up_name(tp))
    target = with_clip(target, result)
    frames = max(1, round(length * fps))
    # First at the origin: where do they go, how wide do they reach?
    still = {"mode": "fixed"}
    probe = _scene(_document(clip_name, result, scales, ups, ([0, 0, 0], [0, 0, 0]), still, size, fps, length, out),
                   source, target)
    ps, pt, joints = _positions(probe, fps, frames)
    travel = pt[-1].mean(axis=0) - pt[0].mean(axis=0)
    travel[1] = 0.0
    height = ht * st
    facing = _facing(joints, tp.roles)
    # side by side across where they go (in place: where the target faces)
    along = travel / np.linalg.norm(travel) if np.linalg.norm(travel) > 0.5 * height else facing
    across = np.cross([0.0, 1.0, 0.0], along)
    lateral = max(float(np.ptp(ps.reshape(-1, 3) @ across)), float(np.ptp(pt.reshape(-1, 3) @ across)))
    gap = 0.5 * min(lateral, 2.0 * height) + 0.3 * height
    places = ([float(v) for v in -gap * across], [float(v) for v in gap * across])
    scene = _scene(_document(clip_name, result, scales, ups, places, still, size, fps, length, out), source, target)
    run = build(scene)
    world = run.world
    # The camera: three-quarters in front, at a distance that fits the pair's width and height.
    view = facing * 0.8 + across * 0.45
    view /= np.linalg.norm(view)
    fov = 40.0
    half_v = math.radians(fov) / 2
    half_h = math.atan(math.tan(half_v) * size[0] / size[1])
    span = 2 * gap + min(lateral, 2.0 * height)
    dist = 1.25 * max(0.5 * height / math.tan(half_v), 0.5 * span / math.tan(half_h))
    centres = _centres(pt, ps, fps, frames)
    with Renderer(size[0], size[1]) as renderer:
        for model, (ids, rgb) in run.tints.items():
            renderer.set_tint(model, ids, rgb)
        with open_writer(out, fps=fps, size=tuple(size)) as writer:
            for f in range(frames):
                world.step(1.0 / fps if f else 0.0)
                look = centres[f] + np.array([0.0, 0.5 * height, 0.0])
                eye = look + view * dist + np.array([0.0, 0.25 * height, 0.0])
                camera = Camera(position=tuple(eye), target=tuple(look), yfov_deg=fov)
                writer.write(renderer.render(world, camera))
    return {"output": str(out), "frames": frames, "seconds": frames / fps}


def _centres(pt, ps, fps, frames, every=3) -> np.ndarray:
    """``(frames, 3)``: the pair's midpoint on the ground in each frame (from the probe's every
    ``every``-th frame, both figures at the origin: their places are symmetric about it),
    smoothed over a second so the camera glides."""
    mid = 0.5 * (pt.mean(axis=1) + ps.mean(axis=1))
    mid[:, 1] = 0.0
    idx = np.arange(frames)
    at = np.minimum(np.arange(len(mid)) * every, frames - 1)
    full = np.stack([np.interp(idx, at, mid[:, k]) for k in range(3)], axis=1)
    half = max(1, round(0.5 * fps))
    pad = np.pad(full, ((half, half), (0, 0)), mode="edge")
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(3)], axis=1)

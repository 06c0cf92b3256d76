"""Impostors: far characters drawn as camera-facing textured quads from a sprite atlas.

(The atlas is drawn by :func:`oslecs.render.build_atlas`; this module holds what needs no GL.)

An atlas is made per model and clip the first time a renderer needs it: the model alone, lit by
the frame's lights, rendered from ``AZIMUTHS`` directions around it at each of ``ELEVATIONS``
heights, at ``PHASES`` times through the clip, each into a ``TILE`` x ``TILE`` sprite (a narrow
perspective, nearly orthographic, framing the clip's bounding sphere). Each sprite is rendered
three times: on black and on white (their difference is its coverage, alpha) and with every
tinted material black, so that a character's tint multiplies only what it multiplies on the mesh
(:meth:`oslecs.render.Renderer.set_tint`): colour = fixed + tint x (base - fixed).

A character drawn as an impostor takes the sprite nearest to the direction the camera sees it
from, in its own frame (its placement's rotation), and to the phase of its strongest layer; the
quad, centred where the sprite's centre is on the character and as large as the sprite frames it
(times the placement's scale), faces the camera. Lighting is the sprite's: as for a character
facing +Z under the same lights (a character turned away from them is lit a little wrong: at the
few pixels an impostor covers, measured within issue 23's budget; see benchmarks/quality.py).

Which characters are impostors is decided once a frame, before the step, by
:class:`oslecs.culling.ViewDetail` (``impostor_below_px``: the projected diameter of a
character's bounding sphere, with hysteresis): their ``mesh_level`` is :data:`IMPOSTOR`, they are
not skinned, and their joints are still animated (contact shadows, attachments, the switch back).
"""

from __future__ import annotations

import numpy as np

__all__ = ["IMPOSTOR", "IMPOSTOR_BELOW_PX", "IMPOSTOR_SHARE", "Atlas", "quads"]

#: ``mesh_level`` of a character drawn as an impostor (not skinned).
IMPOSTOR = -1
#: ``[level_of_detail] impostor_below_px``'s default: the projected bounding-sphere diameter below
#: which a character may be an impostor (within IMPOSTOR_SHARE; RESULTS.md "Rendering at scale").
IMPOSTOR_BELOW_PX = 24.0
#: ``[level_of_detail] impostor_share``'s default: the largest share of the drawn characters'
#: projected area drawn as impostors (the smallest first). A sprite keeps 80-90% of a small
#: character's silhouette pixels (an isolated 25 px CesiumMan: IoU 0.80-0.84 against its mesh);
#: a cap at 2% cost 10,000 CesiumMan seen whole at 640x360 0.8% of their frame's silhouette IoU.
IMPOSTOR_SHARE = 0.02
TILE = 64
AZIMUTHS = 16
ELEVATIONS = (0.0, 20.0, 40.0, 60.0)  # degrees above the horizon the sprites are seen from
PHASES = 16


class Atlas:
    """The sprites of one model and clip.

    Attributes
    ----------
    base : (H, W, 4) uint8
        Premultiplied colour and coverage, tiles in rows (top row first).
    fixed : (H, W, 4) uint8
        The same with tinted materials black (premultiplied, same coverage).
    centre : (3,) float64
        Model-space point each sprite is centred on.
    half : float
        Half the side of the square each sprite frames, model units.
    columns : int
        Tiles per atlas row (AZIMUTHS); tile ``(elevation * PHASES + phase) * AZIMUTHS + azimuth``.
    crops : (tiles, 4) float64
        The part of each tile its sprite covers, ``(x0, y0, x1, y1)`` in fractions of the tile (x
        right, y down): the quad is drawn over that part only.
    """

    def __init__(self, base, fixed, centre, half, columns, tile, crops):
        self.base, self.fixed = base, fixed
        self.centre, self.half, self.columns, self.tile = centre, float(half), int(columns), int(tile)
        self.crops = crops


def frame_bounds(model, clip) -> tuple:
    """``(centre (3,), half)``: a model-space point and a radius around it that holds the skinned
    mesh at every phase of the clip (so its square frames the character from any direction)."""
    from .world import World

    world = World()
    dur = max(model.clips[clip].duration, 1e-6)
    times = (np.arange(PHASES) + 0.5) / PHASES * dur
    world.spawn(model, PHASES, clip=clip, time=times, speed=0.0)
    world.step(0.0)
    v = np.asarray(world.vertices(model), np.float64).reshape(-1, 3)
    c0 = 0.5 * (v.min(axis=0) + v.max(axis=0))
    half = float(np.max(np.linalg.norm(v - c0, axis=1))) * 1.02 + 1e-6
    return c0, half


def crops(alpha: np.ndarray, tile: int) -> np.ndarray:
    """``(tiles, 4) float64``: each tile's covered rectangle ``(x0, y0, x1, y1)`` in fractions of the
    tile (x right, y down), one texel of margin; an empty tile gets an empty rectangle."""
    h, w = alpha.shape
    t = alpha.reshape(h // tile, tile, w // tile, tile).transpose(0, 2, 1, 3).reshape(-1, tile, tile) > 0
    out = np.zeros((len(t), 4))
    cols, rows = t.any(axis=1), t.any(axis=2)
    for k in range(len(t)):
        xs, ys = np.flatnonzero(cols[k]), np.flatnonzero(rows[k])
        if len(xs):
            out[k] = (max(xs[0] - 1, 0), max(ys[0] - 1, 0), min(xs[-1] + 2, tile), min(ys[-1] + 2, tile))
    return out / tile


def dominant_layers(table, n: int) -> tuple:
    """``(clip (n,) int32, phase (n,) float64)`` of each row's strongest layer (-1: no clip)."""
    c = table.columns
    clips = c["layer_clip"][:n]
    weight = np.where(clips >= 0, c["layer_weight"][:n], -np.inf)
    k = np.argmax(weight, axis=1)
    rows = np.arange(n)
    clip = clips[rows, k]
    dur = table.runtime.durations
    t = c["layer_sample_time"][:n][rows, k]
    phase = np.where(clip >= 0, t / np.maximum(dur[np.maximum(clip, 0)], 1e-9), 0.0)
    return clip.astype(np.int32), phase % 1.0


def quads(atlas: Atlas, placements: np.ndarray, phase: np.ndarray, view: np.ndarray) -> tuple:
    """``(corners (n, 4, 3) float32, uv (n, 4, 2) float32)``: each impostor's quad (facing the
    camera of view matrix ``view``: its right and up) and its sprite's texture rectangle, corners
    in the order top-left, top-right, bottom-right, bottom-left."""
    p = np.asarray(placements, np.float64)
    n = len(p)
    lin = p[:, :3, :3]
    scale = np.linalg.norm(lin[:, :, 0], axis=1)
    centre = np.einsum("nij,j->ni", lin, atlas.centre) + p[:, :3, 3]
    eye = -view[:3, :3].T @ view[:3, 3]
    d = np.einsum("nji,nj->ni", lin, eye[None] - centre) / np.maximum(scale, 1e-12)[:, None] ** 2
    az = np.arctan2(d[:, 0], d[:, 2])
    a = np.round(az / (2 * np.pi / AZIMUTHS)).astype(np.int64) % AZIMUTHS
    el = np.degrees(np.arctan2(d[:, 1], np.hypot(d[:, 0], d[:, 2])))
    e = np.argmin(np.abs(el[:, None] - np.asarray(ELEVATIONS)[None]), axis=1)
    ph = np.floor(np.asarray(phase) * PHASES).astype(np.int64) % PHASES
    k = (e * PHASES + ph) * AZIMUTHS + a
    right, up = view[0, :3], view[1, :3]
    h = (atlas.half * scale)[:, None]
    x0, y0, x1, y1 = (atlas.crops[k, i][:, None] for i in range(4))
    left, top = centre + h * (2 * x0 - 1) * right, h * (1 - 2 * y0) * up  # the tile spans -h..h each way
    rgt, bot = centre + h * (2 * x1 - 1) * right, h * (1 - 2 * y1) * up
    corners = np.stack([left + top, rgt + top, rgt + bot, left + bot], axis=1)
    rows, cols = atlas.base.shape[0] // atlas.tile, atlas.columns
    u0, v0 = (k % cols + x0[:, 0]) / cols, (k // cols + y0[:, 0]) / rows
    u1, v1 = (k % cols + x1[:, 0]) / cols, (k // cols + y1[:, 0]) / rows
    uv = np.stack([np.stack([u0, v0], 1), np.stack([u1, v0], 1), np.stack([u1, v1], 1), np.stack([u0, v1], 1)],
                  axis=1)
    return corners.astype(np.float32), uv.astype(np.float32).reshape(n, 4, 2)

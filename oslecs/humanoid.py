"""A procedural humanoid: skeleton, smooth skinned clothed mesh and walk/run/idle/wave clips.

:func:`humanoid` builds a complete :class:`~oslecs.model.Model` from numbers alone, so a demo or a
test needs no third-party asset. The same arguments always give a bit-identical model.

- **Axes and units**: metres, +Y up, facing +Z, the character's left towards +X; at rest it stands
  on ``y = 0`` with the ``Hips`` root at hip height (0.54 x height).
- **Rest pose**: a relaxed A-pose, arms straight and 45 degrees below horizontal, legs straight and
  parallel. Every rest rotation is the identity, so joint frames are parallel to the model axes.
- **Joints** (:data:`HUMANOID_JOINTS`, 23, depth-first, MotionBuilder/CMU names): Hips, Spine,
  Spine1, Spine2, Neck, Head, HeadTop_End, then Left/Right Shoulder, Arm, ForeArm, Hand, then
  Left/Right UpLeg, Leg, Foot, ToeBase.
- **Mesh**: about 3,200 vertices of tapered, lofted tubes (torso with pelvis, neck, head with a
  nose, arms, hands, legs, shoes), each limb one continuous tube skinned with smooth weights
  across its joints (up to 4 influences), area-weighted normals, a uv atlas (one tile per part),
  and five primitives/materials: ``skin``, ``hair``, ``shirt``, ``trousers``, ``shoes``. Vertex
  colours hold each region's default colour (``model.metadata["region_colors"]``) and every
  material's ``base_color`` is white, so glTF-style ``base_color x vertex colour`` shows the
  default outfit and a renderer tints a region by replacing its colour per character.
- **Clips** (LINEAR keys, about 30 per second, made by :mod:`oslecs.humanoid_clips`):

  ======  ==================  ==========================================================
  clip    duration            what
  ======  ==================  ==========================================================
  walk    1.05 s, loop        in place: no root travel; the character is meant to move
                              forward at ``metadata["walk_speed"]`` (stride 0.68 x height
                              per cycle: 1.13 m/s at 1.75 m); arms swing opposite the legs
  run     0.70 s, loop        in place, with a flight phase, ``metadata["run_speed"]``
                              (1.11 x height per cycle: 2.79 m/s at 1.75 m); 60 keys/s
  idle    3.50 s, loop        breathing, weight shift from foot to foot, head turn
  wave    2.00 s, one-shot    the right arm raises, waves and returns; only RightShoulder,
                              RightArm, RightForeArm and RightHand move
  ======  ==================  ==========================================================

  Loops end on their first key. Walk and run plant the feet with inverse kinematics: a planted
  foot moves backwards at exactly the clip's speed (at the keys; interpolation between keys
  drifts by about 2 mm), rolls over the heel and the ball of the foot, and stays on the ground:
  the soles dip at most about 2 mm below ``y = 0`` between keys.
"""

from __future__ import annotations

import numpy as np

from .humanoid_clips import FootShape, build_clips
from .model import Material, Model, Primitive, Skeleton, SkinnedMesh
from .procedural import vertex_normals

#: Joint names, in skeleton (depth-first) order.
HUMANOID_JOINTS = (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
)
_PARENTS = ("", "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head",
            "Spine2", "LeftShoulder", "LeftArm", "LeftForeArm",
            "Spine2", "RightShoulder", "RightArm", "RightForeArm",
            "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot",
            "Hips", "RightUpLeg", "RightLeg", "RightFoot")

#: Default colour of each clothing region (RGBA, 0..1), also the vertex colours.
REGION_COLORS = {
    "skin": (0.86, 0.67, 0.53, 1.0),
    "hair": (0.23, 0.15, 0.09, 1.0),
    "shirt": (0.62, 0.7, 0.84, 1.0),  # light, so per-character tints show their hue
    "trousers": (0.3, 0.32, 0.4, 1.0),
    "shoes": (0.13, 0.11, 0.10, 1.0),
}
_REGIONS = tuple(REGION_COLORS)
#: Regions whose colour per-character tints change (clothes, not skin or hair).
_TINTED = ("shirt", "trousers", "shoes")

#: Named builds: a girth factor applied to every radius of the mesh (the skeleton is unchanged).
BUILDS = {"slim": 0.88, "average": 1.0, "sturdy": 1.12, "heavy": 1.25}

#: The A-pose: arms this many degrees below horizontal.
ARM_DROP_DEG = 45.0

# Reference proportions for a 1.75 m figure (metres); everything scales with height / 1.75.
_ARM_DIR = np.array([np.cos(np.radians(ARM_DROP_DEG)), -np.sin(np.radians(ARM_DROP_DEG)), 0.0])
_UPPER_ARM, _FOREARM = 0.30, 0.25
_THIGH, _SHIN = 0.40, 0.415
_WORLD = {
    "Hips": (0.0, 0.945, 0.0),
    "Spine": (0.0, 1.05, 0.0),
    "Spine1": (0.0, 1.17, 0.0),
    "Spine2": (0.0, 1.29, 0.0),
    "Neck": (0.0, 1.46, 0.0),
    "Head": (0.0, 1.575, 0.01),
    "HeadTop_End": (0.0, 1.75, 0.01),
    "LeftShoulder": (0.03, 1.41, 0.0),
    "LeftArm": (0.175, 1.43, 0.0),
    "LeftUpLeg": (0.09, 0.89, 0.0),
    "LeftLeg": (0.09, 0.89 - _THIGH, 0.0),
    "LeftFoot": (0.09, 0.89 - _THIGH - _SHIN, 0.0),
    "LeftToeBase": (0.09, 0.025, 0.135),
}
_FOOT = FootShape(heel=-0.045, heel_back=-0.065, toe=0.215, sole=0.0)


def _rest_world(k: float) -> np.ndarray:
    w = dict(_WORLD)
    w["LeftForeArm"] = tuple(np.array(w["LeftArm"]) + _UPPER_ARM * _ARM_DIR)
    w["LeftHand"] = tuple(np.array(w["LeftForeArm"]) + _FOREARM * _ARM_DIR)
    for name in list(w):
        if name.startswith("Left"):
            x, y, z = w[name]
            w["Right" + name[4:]] = (-x, y, z)
    return k * np.array([w[n] for n in HUMANOID_JOINTS], dtype=np.float64)


def humanoid_skeleton(height: float = 1.75) -> Skeleton:
    """The humanoid's :class:`Skeleton` (identity rest rotations, unit scales) for ``height`` metres."""
    world = _rest_world(height / 1.75)
    parents = np.array([HUMANOID_JOINTS.index(p) if p else -1 for p in _PARENTS])
    local = world - np.where(parents[:, None] >= 0, world[np.maximum(parents, 0)], 0.0)
    j = len(HUMANOID_JOINTS)
    return Skeleton(names=HUMANOID_JOINTS, parents=parents, rest_translation=local,
                    rest_rotation=np.tile([0.0, 0.0, 0.0, 1.0], (j, 1)), rest_scale=np.ones((j, 3)))


# -- geometry -------------------------------------------------------------------------------------

def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _loft(centres, d, u, a, b, cols, pole0, pole1, exponent=1.0):
    """A closed tube of rings (R rings, ``cols`` + 1 columns: the seam column is duplicated) and poles.

    Ring ``i`` is ``centres[i] + a[i] cos'(t) u + b[i] sin'(t) w`` with ``w = d x u`` and
    ``cos'``/``sin'`` raised to ``exponent`` (below 1: boxier). Triangles wind counter-clockwise
    seen from outside. Returns positions (V, 3), triangles (T, 3), uv (V, 2), ring index per vertex
    (-1 and R for the poles).
    """
    d = d / np.linalg.norm(d)
    u = u - d * (u @ d)
    u = u / np.linalg.norm(u)
    w = np.cross(d, u)
    r = len(centres)
    t = np.linspace(0.0, 2.0 * np.pi, cols + 1)
    c, s = np.cos(t), np.sin(t)
    c = np.sign(c) * np.abs(c) ** exponent
    s = np.sign(s) * np.abs(s) ** exponent
    rings = (centres[:, None, :] + a[:, None, None] * c[None, :, None] * u
             + b[:, None, None] * s[None, :, None] * w)
    pos = np.concatenate([pole0[None], rings.reshape(-1, 3), pole1[None]])
    m = cols + 1
    idx = 1 + np.arange(r)[:, None] * m + np.arange(m)[None, :]
    k = np.arange(cols)
    tris = [np.stack([np.zeros(cols, np.int64), idx[0, k + 1], idx[0, k]], 1)]
    if r > 1:
        a0, b0 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        a1, b1 = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        tris += [np.stack([a0, b0, a1], 1), np.stack([b0, b1, a1], 1)]
    tris.append(np.stack([idx[-1, k], idx[-1, k + 1], np.full(cols, len(pos) - 1)], 1))
    uv = np.concatenate([[[0.5, 0.0]],
                         np.stack(np.broadcast_arrays(np.arange(m)[None, :] / cols,
                                                      (np.arange(r)[:, None] + 1) / (r + 1)), -1).reshape(-1, 2),
                         [[0.5, 1.0]]])
    ring = np.concatenate([[-1], np.repeat(np.arange(r), m), [r]])
    return pos, np.concatenate(tris), uv, ring, cols


def _capsule(origin, d, u, knots, *, rings, cols, cap0, cap1, cap_rings=4, exponent=1.0, girth=1.0):
    """A tapered capsule along ``d`` from ``origin``: ``knots`` rows ``(s, a, b, off_u, off_w)``.

    Radii ``a`` (along ``u``), ``b`` (along ``d x u``) and centre offsets are interpolated at
    ``rings`` body rings between the first and last ``s``; rounded caps of length ``cap0`` and
    ``cap1`` close the ends. Returns the :func:`_loft` arrays and the axial coordinate ``s``.
    """
    d = np.asarray(d, float) / np.linalg.norm(d)
    u = np.asarray(u, float) - d * (np.asarray(u, float) @ d)
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    kn = np.asarray(knots, float)
    body = np.linspace(kn[0, 0], kn[-1, 0], rings)
    phi = np.linspace(0.0, 0.5 * np.pi, cap_rings + 1)[1:-1]
    s_all = np.concatenate([kn[0, 0] - cap0 * np.cos(phi), body, kn[-1, 0] + cap1 * np.cos(phi[::-1])])
    scale = np.concatenate([np.sin(phi), np.ones(rings), np.sin(phi[::-1])])
    sc = np.clip(s_all, kn[0, 0], kn[-1, 0])
    a = np.interp(sc, kn[:, 0], kn[:, 1]) * scale * girth
    b = np.interp(sc, kn[:, 0], kn[:, 2]) * scale * girth
    off = np.interp(sc, kn[:, 0], kn[:, 3])[:, None] * u + np.interp(sc, kn[:, 0], kn[:, 4])[:, None] * w
    origin = np.asarray(origin, float)
    centres = origin + s_all[:, None] * d + off
    pole0 = origin + (kn[0, 0] - cap0) * d + off[0]
    pole1 = origin + (kn[-1, 0] + cap1) * d + off[-1]
    pos, tri, uv, ring, m = _loft(centres, d, u, a, b, cols, pole0, pole1, exponent)
    s = np.concatenate([[kn[0, 0] - cap0], s_all, [kn[-1, 0] + cap1]])[ring + 1]
    return pos, tri, uv, ring, m, s


def _ellipsoid(centre, radii, *, rings, cols):
    """An axis-aligned ellipsoid (poles on the y axis); returns the :func:`_loft` arrays."""
    theta = np.linspace(0.0, np.pi, rings + 2)[1:-1]
    cy = centre[1] - radii[1] * np.cos(theta)
    centres = np.stack([np.full(rings, centre[0]), cy, np.full(rings, centre[2])], 1)
    sin = np.sin(theta)
    return _loft(centres, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), radii[0] * sin, radii[2] * sin,
                 cols, np.array(centre) - [0, radii[1], 0], np.array(centre) + [0, radii[1], 0])


def _chain_weights(s, joints, bounds, halves, num_joints):
    """Dense ``(V, J)`` weights along a chain: ``joints[i]`` up to ``bounds[i]``, blended over ``halves[i]``."""
    w = np.zeros((len(s), num_joints))
    upto = np.ones(len(s))  # weight still to hand out to later joints
    for i, jt in enumerate(joints):
        if i < len(bounds):
            after = _smoothstep((s - bounds[i] + halves[i]) / (2.0 * halves[i]))
            here = upto * (1.0 - after)
        else:
            after, here = 0.0, upto
        w[:, jt] += here
        upto = upto - here
    return w


def _seam_normals(normals, ring, cols):
    """Average the normals of the duplicated seam columns so the seam does not show."""
    m = cols + 1
    body = np.flatnonzero((ring >= 0) & (ring <= ring.max() - 1))
    first = body[(body - 1) % m == 0]
    last = first + cols
    n = normals[first] + normals[last]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    normals[first] = n
    normals[last] = n
    return normals


def _region_of_s(s_tri, edges, names):
    """Region index per triangle: ``names[i]`` for ``s`` below ``edges[i]``, the last name above.

    ``s_tri`` is the lowest axial coordinate of each triangle, so both halves of a quad fall in
    the same region and region edges follow the rings (no zig-zag).
    """
    return np.array([_REGIONS.index(n) for n in names])[np.searchsorted(np.asarray(edges), s_tri)]


def _build_parts(skeleton: Skeleton, k: float, girth: float):
    j = skeleton.num_joints
    idx = skeleton.index
    pos_rest = skeleton.rest_world[:, :3, 3]
    parts = []  # (positions, triangles, uv, weights (V, J), region per triangle)

    def add(pos, tri, uv, ring, cols, weights, regions):
        n = _seam_normals(vertex_normals(pos, tri).astype(np.float64), ring, cols)
        parts.append((pos, tri, uv, n, weights, regions))

    def centroid(values, tri):
        return values[tri].mean(axis=1)

    # torso and pelvis: one tube from the crotch to the base of the neck
    torso = np.array([[0.84, 0.150, 0.100, 0, 0.000], [0.90, 0.165, 0.105, 0, 0.005], [0.97, 0.165, 0.105, 0, 0.008],
                      [1.05, 0.150, 0.095, 0, 0.000], [1.12, 0.140, 0.092, 0, -0.005], [1.21, 0.150, 0.100, 0, -0.010],
                      [1.30, 0.165, 0.108, 0, -0.012], [1.38, 0.180, 0.098, 0, -0.005], [1.43, 0.185, 0.085, 0, 0.0]])
    torso[:, 0] *= k
    torso[:, 1:] *= k
    pos, tri, uv, ring, cols, s = _capsule([0, 0, 0], [0, 1, 0], [1, 0, 0], torso, rings=16, cols=26,
                                           cap0=0.05 * k, cap1=0.075 * k, exponent=0.85, girth=girth)
    chain = [idx(n) for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck")]
    bounds = pos_rest[chain[1:], 1]
    w = _chain_weights(s, chain, bounds, np.array([0.05, 0.05, 0.05, 0.04]) * k, j)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        f = _smoothstep((sign * pos[:, 0] - 0.07 * k) / (0.09 * k)) * _smoothstep((pos[:, 1] - 1.30 * k) / (0.09 * k))
        w *= (1.0 - 0.85 * f)[:, None]
        w[:, idx(side + "Shoulder")] += 0.85 * f
    add(pos, tri, uv, ring, cols, w, _region_of_s(s[tri].min(axis=1), [1.0 * k], ["trousers", "shirt"]))

    # neck
    neck = np.array([[1.38, 0.052, 0.055, 0, 0.0], [1.50, 0.050, 0.052, 0, 0.0], [1.58, 0.048, 0.050, 0, -0.01]])
    neck *= k
    pos, tri, uv, ring, cols, s = _capsule([0, 0, 0], [0, 1, 0], [1, 0, 0], neck, rings=5, cols=12,
                                           cap0=0.02 * k, cap1=0.02 * k, cap_rings=2, girth=girth)
    w = _chain_weights(s, [idx("Spine2"), idx("Neck"), idx("Head")], [1.43 * k, 1.56 * k], [0.03 * k, 0.03 * k], j)
    add(pos, tri, uv, ring, cols, w, np.full(len(tri), _REGIONS.index("skin")))

    # head (hair on the crown and the back) and nose
    hc = np.array([0.0, 1.635, 0.018]) * k
    hr = np.array([0.078, 0.115, 0.098]) * k * girth ** 0.3
    pos, tri, uv, ring, cols = _ellipsoid(hc, hr, rings=14, cols=20)
    w = np.zeros((len(pos), j))
    w[:, idx("Head")] = 1.0
    rel = (centroid(pos, tri) - hc) / hr
    hair = rel[:, 1] - 0.9 * np.minimum(rel[:, 2], 0.0) + 0.25 * np.maximum(rel[:, 2], 0.0) > 0.42
    hair |= (rel[:, 2] < -0.35) & (rel[:, 1] > -0.25)
    add(pos, tri, uv, ring, cols, w, np.where(hair, _REGIONS.index("hair"), _REGIONS.index("skin")))
    nose_c = hc + np.array([0.0, -0.012, hr[2] * 0.96])
    pos, tri, uv, ring, cols = _ellipsoid(nose_c, np.array([0.013, 0.022, 0.02]) * k, rings=4, cols=8)
    w = np.zeros((len(pos), j))
    w[:, idx("Head")] = 1.0
    add(pos, tri, uv, ring, cols, w, np.full(len(tri), _REGIONS.index("skin")))

    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        mirror = np.array([sign, 1.0, 1.0])
        d_arm = _ARM_DIR * mirror
        # arm: shoulder cap to wrist in one tube, short sleeve
        arm = np.array([[0.00, 0.058, 0.060, 0, 0], [0.08, 0.052, 0.054, 0, 0], [0.20, 0.045, 0.046, 0, 0],
                        [0.30, 0.039, 0.040, 0, 0], [0.36, 0.041, 0.042, 0, 0], [0.46, 0.034, 0.033, 0, 0],
                        [0.55, 0.027, 0.024, 0, 0]]) * k
        origin = pos_rest[idx(side + "Arm")]
        pos, tri, uv, ring, cols, s = _capsule(origin, d_arm, [0, 0, 1], arm, rings=16, cols=12,
                                               cap0=0.06 * k, cap1=0.02 * k, girth=girth)
        ch = [idx(side + n) for n in ("Shoulder", "Arm", "ForeArm", "Hand")]
        w = _chain_weights(s, ch, np.array([-0.015, _UPPER_ARM, _UPPER_ARM + _FOREARM]) * k,
                           np.array([0.04, 0.045, 0.025]) * k, j)
        add(pos, tri, uv, ring, cols, w, _region_of_s(s[tri].min(axis=1), [0.17 * k], ["shirt", "skin"]))
        # hand: a flattened capsule, palm facing the body
        hand = np.array([[0.015, 0.030, 0.020, 0, 0], [0.06, 0.044, 0.021, 0, 0], [0.11, 0.040, 0.017, 0, 0],
                         [0.15, 0.030, 0.013, 0, 0]]) * k
        origin = pos_rest[idx(side + "Hand")]
        pos, tri, uv, ring, cols, s = _capsule(origin, d_arm, [0, 0, 1], hand, rings=6, cols=10,
                                               cap0=0.02 * k, cap1=0.025 * k, cap_rings=3, girth=girth ** 0.5)
        w = _chain_weights(s, [idx(side + "ForeArm"), idx(side + "Hand")], [0.0], [0.02 * k], j)
        add(pos, tri, uv, ring, cols, w, np.full(len(tri), _REGIONS.index("skin")))
        # leg: hip to ankle in one tube
        leg = np.array([[0.00, 0.086, 0.088, -0.008, 0], [0.10, 0.080, 0.083, -0.004, 0.003],
                        [0.25, 0.064, 0.067, 0, 0.002], [0.40, 0.050, 0.053, 0, 0.004], [0.48, 0.052, 0.056, 0, -0.004],
                        [0.56, 0.055, 0.060, 0, -0.012], [0.70, 0.041, 0.043, 0, -0.004], [0.80, 0.036, 0.038, 0, 0]])
        leg *= k
        leg[:, 3] *= sign
        origin = pos_rest[idx(side + "UpLeg")]
        pos, tri, uv, ring, cols, s = _capsule(origin, [0, -1, 0], [1, 0, 0], leg, rings=22, cols=14,
                                               cap0=0.06 * k, cap1=0.035 * k, girth=girth)
        ch = [idx("Hips")] + [idx(side + n) for n in ("UpLeg", "Leg", "Foot")]
        w = _chain_weights(s, ch, np.array([-0.03, _THIGH, _THIGH + _SHIN]) * k, np.array([0.05, 0.05, 0.03]) * k, j)
        add(pos, tri, uv, ring, cols, w, np.full(len(tri), _REGIONS.index("trousers")))
        # shoe: heel to toe, flat sole on y = 0 (its centre sits one half-height above the ground)
        ankle = pos_rest[idx(side + "Foot")]
        foot = np.array([[_FOOT.heel, 0.036, 0.048], [-0.02, 0.040, 0.050], [0.04, 0.046, 0.044], [0.10, 0.050, 0.034],
                         [0.135, 0.050, 0.030], [0.17, 0.046, 0.025], [0.19, 0.038, 0.021]]) * k
        shoe_girth = girth ** 0.25
        foot = np.concatenate([foot, np.zeros((len(foot), 1)), (foot[:, 2:3] * shoe_girth - ankle[1])], axis=1)
        foot[:, 1] *= shoe_girth
        foot[:, 2] *= shoe_girth
        pos, tri, uv, ring, cols, s = _capsule(ankle, [0, 0, 1], [1, 0, 0], foot, rings=10, cols=16,
                                               cap0=(_FOOT.heel - _FOOT.heel_back) * k,
                                               cap1=(_FOOT.toe - 0.19) * k, cap_rings=3, exponent=0.6)
        ball = pos_rest[idx(side + "ToeBase")][2] - ankle[2]
        w = _chain_weights(s, [idx(side + "Foot"), idx(side + "ToeBase")], [ball - 0.015 * k], [0.015 * k], j)
        add(pos, tri, uv, ring, cols, w, np.full(len(tri), _REGIONS.index("shoes")))
    return parts


def _assemble(parts):
    """Split the parts into one primitive per region (shared vertices duplicated at region edges)."""
    tiles = int(np.ceil(np.sqrt(len(parts))))
    pos_all, tri_all, uv_all, n_all, w_all, reg_all = [], [], [], [], [], []
    base = 0
    for i, (pos, tri, uv, n, w, reg) in enumerate(parts):
        pos_all.append(pos)
        tri_all.append(tri + base)
        # one atlas tile per part, with a small margin
        uv_all.append((np.array([i % tiles, i // tiles]) + 0.02 + 0.96 * uv) / tiles)
        n_all.append(n)
        w_all.append(w)
        reg_all.append(reg)
        base += len(pos)
    pos, tri, uv = np.concatenate(pos_all), np.concatenate(tri_all), np.concatenate(uv_all)
    nrm, w, reg = np.concatenate(n_all), np.concatenate(w_all), np.concatenate(reg_all)
    order, prims, start = [], [], 0
    for r, region in enumerate(_REGIONS):
        t = tri[reg == r]
        used, local = np.unique(t, return_inverse=True)
        order.append(used)
        prims.append(Primitive(name=f"humanoid/{region}", vertex_start=start, vertex_count=len(used),
                               triangles=local.reshape(-1, 3),
                               material=Material(name=region, base_color=(1.0, 1.0, 1.0, 1.0),
                                                 tinted=region in _TINTED)))
        start += len(used)
    order = np.concatenate(order)
    colors = np.concatenate([np.tile(REGION_COLORS[r], (p.vertex_count, 1)) for r, p in zip(_REGIONS, prims)])
    # at most 4 influences per vertex: keep the largest (stable order for determinism), renormalise
    w = w[order]
    kmax = min(4, int((w > 1e-6).sum(axis=1).max()))
    top = np.argsort(-w, axis=1, kind="stable")[:, :kmax]
    tw = np.take_along_axis(w, top, axis=1)
    tw = np.where(tw > 1e-6, tw, 0.0)
    tw /= tw.sum(axis=1, keepdims=True)
    top = np.where(tw > 0, top, 0)
    return pos[order], nrm[order], uv[order], colors, top, tw, tuple(prims)


def humanoid(name: str = "humanoid", *, height: float = 1.75, build: dict | None = None) -> Model:
    """Build the procedural humanoid (see the module docstring for the joints, mesh and clips).

    Parameters
    ----------
    name : str
    height : float
        Standing height in metres (head top at ``y = height``); every length scales with it.
    build : None, float or str
        Girth of the mesh: a factor in [0.7, 1.5] or one of :data:`BUILDS` (None: ``"average"``).
        The skeleton and clips do not change with the build.
    """
    height = float(height)
    if not np.isfinite(height) or not 0.3 <= height <= 3.0:
        raise ValueError(f"humanoid: height must be between 0.3 and 3.0 metres, got {height}")
    if build is None:
        girth = 1.0
    elif isinstance(build, str):
        if build not in BUILDS:
            raise ValueError(f"humanoid: unknown build {build!r}; expected a factor or one of {', '.join(BUILDS)}")
        girth = BUILDS[build]
    else:
        girth = float(build)
        if not np.isfinite(girth) or not 0.7 <= girth <= 1.5:
            raise ValueError(f"humanoid: build factor must be between 0.7 and 1.5, got {build}")
    k = height / 1.75
    skeleton = humanoid_skeleton(height)
    parts = _build_parts(skeleton, k, girth)
    pos, nrm, uv, colors, ij, iw, prims = _assemble(parts)
    rest = skeleton.rest_world
    mesh = SkinnedMesh(positions=pos, normals=nrm, influence_joints=ij, influence_weights=iw,
                       palette_joints=np.arange(skeleton.num_joints), palette_inverse_bind=np.linalg.inv(rest),
                       primitives=prims, uvs=uv, colors=colors)
    clips, info = build_clips(skeleton, height, _FOOT.scaled(k))
    metadata = {
        "generator": "oslecs.humanoid",
        "height": height,
        "build": girth,
        "rest_pose": f"A-pose, arms {ARM_DROP_DEG:g} degrees below horizontal",
        "in_place": True,
        "region_colors": tuple((r, REGION_COLORS[r]) for r in _REGIONS),
        **info,
    }
    return Model(name=str(name), skeleton=skeleton, mesh=mesh, clips=clips, units="m", up_axis="+Y",
                 source="procedural:humanoid", metadata=metadata)

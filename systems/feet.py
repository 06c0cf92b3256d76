"""Stage 4a: plant feet, after forward kinematics, before the post-effects.

For the characters of a table's feet group (:class:`oslecs.feet.FeetGroup`, made by
:meth:`oslecs.World.plant_feet`), on ``world_matrices (n, J, 4, 4)``, one parallel pass per frame:

1. **Contact.** A foot is low when its ankle or toe is within :data:`CONTACT_HEIGHT` leg lengths
   of its planted height (each measured over the model's clips when the group was made) above the
   character's floor (its placement's height). Its pivot is the toe (the ball, about which a flat
   foot turns and a heel rises) unless the toe is the higher of the two over its planted height by
   :data:`PIVOT_BIAS` of that band (a heel strike): then the ankle.
2. **Lock.** A low foot whose pivot moves horizontally slower than :data:`CONTACT_SPEED` leg
   lengths a second, or that touches (within :data:`TOUCH` of the band: a blend sliding it on the
   floor), is locked where it is drawn: from then on the pivot stays at its lock point (the other
   end of the foot turns about it as animated), at the animated height, so a walk played a little
   too fast or too slow, a start, a stop or a turn does not slide it. It is released when it is no
   longer low or lifts (rises faster than :data:`LIFT_SPEED`), and blends back to the animated
   foot over :data:`BLEND_S` once it is off the ground (above half the contact band: a released
   foot does not slide back on the floor; one that comes back down is locked again where it is).
   When the animated foot has drifted :data:`MAX_DRIFT` leg lengths from a lock still on the
   ground, or the leg cannot reach it (:data:`MAX_REACH`), the foot steps there instead: over
   :data:`STEP_S`, lifted on the way (a turn on the spot, a blend into a walk). A jump of the
   animated foot (a clip whose root motion loops back, a character moved) frees it at once: no
   blend across a cut.
3. **Ground.** Each target is raised by how much higher the ground is under it than under the
   character (:mod:`oslecs.ground`); the hips (and everything below them) are lowered by the
   largest drop of the feet, smoothed over :data:`PELVIS_S`, so that the lower foot can reach.
4. **Legs.** A two-bone solve (:func:`oslecs.ik.solve_two_bone`) takes each ankle to its target,
   the foot keeping its world rotation (tilted towards the ground's normal by ``tilt`` while
   planted); the joints below the legs are recomputed from their local pose.

A leg whose target is its animated ankle (free, on ground level with the character's) is left
untouched, so on flat ground without locks the stage changes nothing. The state (locks, weights,
the last pivot, the time of the last update) lives in the group; a row updated at a reduced rate
measures speeds over the time since its last update.
"""

from __future__ import annotations

import math

from numba import njit, prange

from oslecs.ground import ground_arrays, height_at, normal_at
from oslecs.ik import _between, solve_two_bone

from ._quat import JIT
from .columns import live
from .local_to_model import joint_rows, local_matrix, store_product
from .update_rate import ALL_ROWS, due_rows

#: A foot is in contact within this many leg lengths of its planted height ...
CONTACT_HEIGHT = 0.05
#: ... and locks while its pivot (toe or heel) moves slower than this many leg lengths per second ...
CONTACT_SPEED = 0.5
#: ... or at any speed when within this share of that band of its planted height (touching).
TOUCH = 0.2
#: A locked foot lifts off (is released) once its sole is this share of the contact band up and
#: rising faster than this many leg lengths per second.
LIFT_HEIGHT = 0.2
LIFT_SPEED = 0.2
#: A locked foot whose animated position is this many leg lengths away, or that would stretch the
#: leg beyond this share of its length (hip to ankle), steps (see :data:`STEP_S`).
MAX_DRIFT = 0.35
MAX_REACH = 1.0
#: A foot whose ankle or toe would be lower over the ground than its planted height by more than
#: this many leg lengths (a blend that dips a toe, a slope under the toe) is raised to it.
FLOOR_TOLERANCE = 0.01
#: A released foot returns to its animated position over this long (seconds).
BLEND_S = 0.2
#: The hips follow the ground's drop under the feet with this time constant (seconds).
PELVIS_S = 0.12

#: A flat foot turns about its toe (ball): the toe is the pivot unless it is higher over its
#: planted height than the heel by this share of the contact band.
PIVOT_BIAS = 0.25

#: A foot released by drift while still on the ground steps to its animated place: over this long
#: (seconds), lifted by at most this many leg lengths on the way.
STEP_S = 0.25
STEP_HEIGHT = 0.06

FREE, LOCKED, RELEASING, STEPPING = 0, 1, 2, 3


def plant_feet(table, dt: float = 0.0) -> None:
    """Run the table's feet group (``table.feet``) on its due rows; a table without one only has its
    columns checked."""
    placement, lt, lr, ls, model, due = live(table, "plant_feet", "placement", "local_translation", "local_rotation",
                                             "local_scale", "world_matrices", "update_due")
    group = table.feet
    if group is None or not len(group.rows):
        return
    members = group.members_all if due_rows(table) is ALL_ROWS else group.members_all[due[group.rows] != 0]
    if not len(members):
        return
    h, x0, z0, inv = ground_arrays(table.ground)
    _plant(members, group.rows, group.legs, group.bend, group.sole, group.length, group.hips_below, group.below,
           group.settings, group.lock, group.weight, group.state, group.target, group.prev, group.last, group.pelvis,
           float(table.time), h, x0, z0, inv, table.runtime.parents, placement, lt, lr, ls, model)


@njit(**JIT)
def _tilt(h, x0, z0, inv, x, z, f):
    """The rotation (9-tuple) that turns up ``f`` of the way to the ground's normal at (x, z)."""
    if f <= 0.0 or h.shape[0] < 2:
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    nx, ny, nz = normal_at(h, x0, z0, inv, x, z)
    return _between(0.0, 1.0, 0.0, f * nx, 1.0 - f + f * ny, f * nz)


@njit(**JIT)
def _overstretched(pose, u, ax, ay, az, lx, lz, pelvis, leg, h, x0, z0, inv, root):
    """Whether the ankle held at (lx, lz) (at the animated height over the ground there) is beyond
    :data:`MAX_REACH` of the leg from the hip (lowered by ``pelvis``), and farther than animated."""
    hx, hy, hz = float(pose[u, 0, 3]), float(pose[u, 1, 3]) + pelvis, float(pose[u, 2, 3])
    ly = ay + height_at(h, x0, z0, inv, lx, lz) - root
    held = math.sqrt((lx - hx) ** 2 + (ly - hy) ** 2 + (lz - hz) ** 2)
    return held > MAX_REACH * leg and held > math.sqrt((ax - hx) ** 2 + (ay - hy) ** 2 + (az - hz) ** 2)


@njit(parallel=True, **JIT)
def _plant(members, rows, legs, bend, sole, length, hips_below, below, settings, lock, weight, state, target, prev,
           last, pelvis, time, h, x0, z0, inv, parents, placement, lt, lr, ls, model):
    """Plant the feet of the group's members ``members`` (indices into the group's arrays)."""
    for q in prange(members.shape[0]):
        _plant_one(members[q], rows, legs, bend, sole, length, hips_below, below, settings, lock, weight, state,
                   target, prev, last, pelvis, time, h, x0, z0, inv, parents, placement, lt, lr, ls, model)


@njit(**JIT)
def _plant_one(g, rows, legs, bend, sole, length, hips_below, below, settings, lock, weight, state, target, prev,
               last, pelvis, time, h, x0, z0, inv, parents, placement, lt, lr, ls, model):
    """One member's feet (a function of its own: the parallel kernel compiles in a fraction of the time)."""
    n_legs = legs.shape[0]
    i = rows[g]
    pose = model[i]
    floor = float(placement[i, 1, 3])
    scale = math.sqrt(float(placement[i, 0, 0]) ** 2 + float(placement[i, 1, 0]) ** 2 +
                      float(placement[i, 2, 0]) ** 2)
    root = height_at(h, x0, z0, inv, float(placement[i, 0, 3]), float(placement[i, 2, 3]))
    started = last[g] == last[g]  # NaN until the first update
    elapsed = time - last[g] if started else 0.0
    use_lock, tilt, use_pelvis = settings[g, 0] > 0.5, settings[g, 1], settings[g, 2] > 0.5
    drop = 0.0
    moved = False
    changed = 0  # bit k: leg k's target is not its animated ankle
    for k in range(n_legs):
        e, t = legs[k, 2], legs[k, 3]
        ax, ay, az = float(pose[e, 0, 3]), float(pose[e, 1, 3]), float(pose[e, 2, 3])
        tx, ty, tz = ax, ay, az
        if t >= 0:
            tx, ty, tz = float(pose[t, 0, 3]), float(pose[t, 1, 3]), float(pose[t, 2, 3])
        leg = length[k] * scale
        band = CONTACT_HEIGHT * leg
        heel = ay - floor - sole[k, 0] * scale  # over their planted heights
        toe = ty - floor - sole[k, 1] * scale
        # the pivot: the heel (the ankle) while it is the lower over its planted height, else the toe
        on_toe = t >= 0 and toe < heel + PIVOT_BIAS * band
        px, py, pz = (tx, ty, tz) if on_toe else (ax, ay, az)
        low = use_lock and min(heel, toe) <= band
        slow = low
        lifting = False
        if low and started and elapsed > 0.0:
            vx, vz = (px - prev[g, k, 0]) / elapsed, (pz - prev[g, k, 2]) / elapsed
            # a foot on its planted height is in contact at any speed (a blend that slides it on the floor)
            slow = math.sqrt(vx * vx + vz * vz) < CONTACT_SPEED * leg or min(heel, toe) <= TOUCH * band
            lifting = min(heel, toe) > LIFT_HEIGHT * band and (py - prev[g, k, 1]) > LIFT_SPEED * leg * elapsed
        s = state[g, k]
        w = weight[g, k]
        if started and math.hypot(px - prev[g, k, 0], pz - prev[g, k, 2]) > MAX_DRIFT * leg:
            s, w = FREE, 0.0  # the animation jumped (a clip looped back, a character moved): no blend across
        if s == LOCKED:
            ox, oz = (lock[g, k, 2], lock[g, k, 3]) if on_toe else (lock[g, k, 0], lock[g, k, 1])
            if not low or lifting:
                s = RELEASING
            elif math.hypot(px - ox, pz - oz) > MAX_DRIFT * leg or _overstretched(
                    pose, legs[k, 0], ax, ay, az, lock[g, k, 2] + ax - tx if on_toe else lock[g, k, 0],
                    lock[g, k, 3] + az - tz if on_toe else lock[g, k, 1], pelvis[g], leg, h, x0, z0, inv, root):
                s = STEPPING
        elif s == FREE and slow:
            lock[g, k, 0], lock[g, k, 1], lock[g, k, 2], lock[g, k, 3] = ax, az, tx, tz
            s, w = LOCKED, 1.0
        if s == RELEASING and (math.hypot(ax - lock[g, k, 0], az - lock[g, k, 1]) > MAX_DRIFT * leg or _overstretched(
                pose, legs[k, 0], ax, ay, az, lock[g, k, 0], lock[g, k, 1], pelvis[g], leg, h, x0, z0, inv, root)):
            s = STEPPING  # released but still on the ground, and left far behind: step
        elif s == RELEASING and use_lock and min(heel, toe) <= TOUCH * band:
            # back on the ground before it lifted: locked again where it is drawn (last frame's target)
            lock[g, k, 0], lock[g, k, 1] = target[g, k, 0], target[g, k, 2]
            lock[g, k, 2], lock[g, k, 3] = target[g, k, 0] + tx - ax, target[g, k, 2] + tz - az
            s, w = LOCKED, 1.0
        if s == RELEASING:  # the catch-up waits for the foot to leave the ground (half the contact band up)
            up = min(max(2.0 * min(heel, toe) / band - 1.0, 0.0), 1.0)
            w = w - up * elapsed / BLEND_S if elapsed > 0.0 else w
        elif s == STEPPING:
            w = w - elapsed / STEP_S if elapsed > 0.0 else w
        if s == RELEASING or s == STEPPING:
            if w <= 0.0 or not use_lock:
                s, w = FREE, 0.0
        state[g, k], weight[g, k] = s, w
        # the toe's offset from the ankle, as the foot will be drawn (tilted by the ground at the foot)
        ox, oy, oz = tx - ax, ty - ay, tz - az
        nx, nz = (lock[g, k, 0], lock[g, k, 1]) if s == LOCKED else (ax, az)  # where the slope is taken
        target[g, k, 3], target[g, k, 4] = nx, nz
        r = _tilt(h, x0, z0, inv, nx, nz, tilt * w)
        ox, oy, oz = r[0] * ox + r[1] * oy + r[2] * oz, r[3] * ox + r[4] * oy + r[5] * oz, \
            r[6] * ox + r[7] * oy + r[8] * oz
        if s == LOCKED:  # the foot turns about its pivot: the other lock follows
            if on_toe:
                lock[g, k, 0], lock[g, k, 1] = lock[g, k, 2] - ox, lock[g, k, 3] - oz
            else:
                lock[g, k, 2], lock[g, k, 3] = lock[g, k, 0] + ox, lock[g, k, 1] + oz
        e_w = w * w * (3.0 - 2.0 * w)  # eased: a release starts and ends at rest
        if on_toe:  # the pivot goes from its lock to the animated one, the ankle turned about it
            gx, gz = tx + e_w * (lock[g, k, 2] - tx) - ox, tz + e_w * (lock[g, k, 3] - tz) - oz
        else:
            gx, gz = ax + e_w * (lock[g, k, 0] - ax), az + e_w * (lock[g, k, 1] - az)
        rise = height_at(h, x0, z0, inv, gx, gz) - root
        lift = STEP_HEIGHT * leg * math.sin(math.pi * w) if s == STEPPING else 0.0
        gy = ay + rise + lift
        # neither the ankle nor the toe (as the foot is tilted) below its planted height over the ground
        under = floor + rise + sole[k, 0] * scale - gy
        if t >= 0:
            toe_ground = height_at(h, x0, z0, inv, gx + ox, gz + oz) - root
            under = max(under, floor + toe_ground + sole[k, 1] * scale - (gy + oy))
        if under > FLOOR_TOLERANCE * leg:
            gy += under
        target[g, k, 0], target[g, k, 1], target[g, k, 2] = gx, gy, gz
        prev[g, k, 0], prev[g, k, 1], prev[g, k, 2] = px, py, pz
        if s == LOCKED or low:  # the hips follow the feet on the ground, not a swinging one
            drop = min(drop, rise)
        if w > 0.0 or gy != ay:
            moved = True
            changed |= 1 << k
    if not use_pelvis:
        drop = 0.0
    p = pelvis[g]
    p = p + (drop - p) * min(1.0, elapsed / PELVIS_S) if started else drop
    pelvis[g] = p
    last[g] = time
    if not moved and p == 0.0:
        return
    if p != 0.0:
        for b in range(hips_below.shape[0]):
            pose[hips_below[b], 1, 3] += p
    for k in range(n_legs):
        if p == 0.0 and not changed & (1 << k):
            continue  # as animated
        u, m, e = legs[k, 0], legs[k, 1], legs[k, 2]
        solve_two_bone(pose, u, m, e, target[g, k, 0], target[g, k, 1], target[g, k, 2], 1.0, 0.02,
                       bend[k, 0], bend[k, 1], bend[k, 2], 0.0, 0.0, 0.0, 0.0, 1.0)
        f = tilt * weight[g, k]
        if f > 0.0 and h.shape[0] > 1:
            r = _tilt(h, x0, z0, inv, target[g, k, 3], target[g, k, 4], f)
            for col in range(3):
                x, y, z = float(pose[e, 0, col]), float(pose[e, 1, col]), float(pose[e, 2, col])
                pose[e, 0, col] = r[0] * x + r[1] * y + r[2] * z
                pose[e, 1, col] = r[3] * x + r[4] * y + r[5] * z
                pose[e, 2, col] = r[6] * x + r[7] * y + r[8] * z
    for b in range(below.shape[0]):
        d = below[b]
        store_product(joint_rows(model, i, parents[d]), local_matrix(lt, lr, ls, i, d), model, i, d)


"""The humanoid profile of a rig: which joint plays each role, and the figure's axes.

:func:`humanoid_profile` reads a skeleton in one pose as a humanoid: hips, a spine chain up to a
chest, a neck chain up to a head, and per side a clavicle, upper arm, forearm, hand, upper leg,
lower leg, foot and toe (any may be missing). It weighs all the evidence at once:

1. **Candidates.** Only deforming joints (:func:`oslecs.rig.deforming`: armature and mesh nodes,
   IK targets and poles without weights are left out) that are not helpers, fingers, eyes, props
   ... by name (:mod:`oslecs.joint_names`).
2. **Hypotheses.** Every candidate with two leg-like branches and one more branch is tried as the
   branching point of the hips (the legs may branch one joint lower, from a pelvis bone); in
   that branch every joint with two arm-like branches is tried as the chest, the branch left
   over leads to the head. Each limb is a chain along its longest path; which of its joints
   plays upper / lower / end role is chosen by trying every ordered choice.
3. **Score.** Per role, what its name says (:data:`oslecs.joint_names.VOCABULARY`; a name of
   another role counts against), and geometry that holds in any rest pose and any axes: the two
   long bones of a limb are of comparable length, joints between two roles lie on the bone
   between them, a foot and a hand sit at an angle to the bone before them, left and right limbs
   are alike, the legs point away from the head. The best hypothesis over the rest pose (and a
   clip's first frame when the rest pose is not a standing figure) wins. A clear name thus
   decides between geometrically close choices, and geometry decides where names are absent or
   contradict each other; the hips is always a joint above both legs and the spine (the root
   motion moves it), a named pelvis above the branching point included.
4. **IK-target feet.** When a leg chain ends at the lower leg, the deforming joint sitting at the
   end of that bone (or named foot on that side) is its foot, wherever it hangs in the tree.
5. **Sides and axes.** Up points from the feet through the hips to the head; the lateral axis
   from right to left limbs. Which pair is left follows from the facing. Two feet that clearly
   point the same way (toes ahead of the ankles), or two clearly bent knees of a standing
   figure, win over side names (the notes then say the name lied: Bob's ``.L`` limbs are on
   his right); otherwise names decide; without names, the pose (toes forward, knees bent
   forward, elbows back), else the file's conventional facing.
   Axes within 30 degrees of a coordinate axis are snapped to it.

Every role gets a confidence in [0, 1] and a note saying why.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .body import _AXES, _AXIS_NAMES, LIMB_ROLES, ROLES, SIDES, Profile, body_frame, body_up  # noqa: F401  (the API)
from .errors import ApiError
from .model import Model, Skeleton
from .profile_search import _finish, _parse, _Rig
from .table import sample_world


def _empty(skeleton, pos, reference, reference_clip, up_hint, cand):
    up = _AXES[_AXIS_NAMES.get(up_hint, 0)].copy()
    fwd = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.5 else np.array([0.0, -1.0, 0.0])
    return Profile({}, {"spine": (), "neck": ()}, up, fwd, np.cross(up, fwd), pos, reference, reference_clip,
                   score=-np.inf, candidates=cand)


def humanoid_profile(skeleton: Skeleton, positions: ArrayLike | None = None, up_hint: str | None = None, *,
                     eligible: ArrayLike | None = None,
                     reference: str = "rest", reference_clip: str | None = None) -> Profile:
    """Find the humanoid roles of ``skeleton`` in the pose ``positions`` ((J, 3), rest by default).

    ``eligible`` ((J,) bool, default all) marks the joints that may play a role (see
    :func:`oslecs.rig.deforming`). Returns a :class:`Profile`; ``profile.ok`` is False when no
    hips were found (not a biped).
    """
    pos = np.asarray(skeleton.rest_world[:, :3, 3] if positions is None else positions, dtype=np.float64)
    n = skeleton.num_joints
    elig = np.ones(n, bool) if eligible is None else np.asarray(eligible, bool).reshape(n)
    rig = _Rig(skeleton, pos, elig)
    parse = _parse(rig)
    if parse is None:
        return _empty(skeleton, pos, reference, reference_clip, up_hint, rig.cand)
    return _finish(rig, parse, up_hint, reference, reference_clip)


def model_profile(obj: Model | Skeleton, clip: str | None = None) -> Profile:
    """The profile of a Model (its deforming joints; the rest pose, or ``clip``'s first frame
    (else its first clip's) when that reads better as a standing figure) or of a Skeleton."""
    if isinstance(obj, Skeleton):
        return humanoid_profile(obj)
    if not isinstance(obj, Model):
        raise ApiError(f"expected an oslecs.Model or Skeleton, got {type(obj).__name__}")
    from .rig import deforming

    elig = deforming(obj)
    prof = humanoid_profile(obj.skeleton, up_hint=obj.up_axis, eligible=elig)
    if not obj.clips:
        return prof
    name = clip if clip is not None and clip in obj.clips else next(iter(obj.clips))
    pos = sample_world(obj, name, [0.0])[0, :, :3, 3]
    alt = humanoid_profile(obj.skeleton, pos, up_hint=obj.up_axis, eligible=elig, reference=f"clip {name!r} at 0 s",
                           reference_clip=name)
    # The rest pose is the bind pose: keep it unless the clip's pose reads clearly better.
    return alt if alt.score > prof.score + 1.0 else prof

"""Stages 3b and 4b: apply effect groups before (local pose) and after (world matrices) forward kinematics."""

from __future__ import annotations

from numba import njit, prange

from .columns import live
from .local_to_model import joint_rows, local_matrix, store_product
from .update_rate import ALL_ROWS, due_rows

# No cache=True here: each kernel is compiled with one effect function in it (see _kernels), and
# numba's on-disk cache cannot key a kernel on the function it closes over.
_KERNEL_JIT = dict(nogil=True, fastmath=True)

_PRE_COLUMNS = ("layer_clip", "layer_sample_time", "local_translation", "local_rotation", "local_scale")


def apply_pre_effects(table, dt: float = 0.0) -> None:
    """Run every ``"pre"`` effect group of the table on ``local_translation/rotation/scale (n, J, 3|4|3)``.

    Groups run in ``table.effects`` order; each calls its kind's function once per character and
    joint of the group, ``fn(time, phase, params[r], k, joint_data[k], t, q, s)`` with
    ``time = table.time`` and ``phase`` layer 0's normalised clip time (see :mod:`oslecs.effects`).
    Reads ``layer_clip``, ``layer_sample_time`` for the phase. A table without effect groups only
    has its columns checked.
    """
    clip, sample_time, lt, lr, ls = live(table, "apply_pre_effects", *_PRE_COLUMNS)
    durations = table.runtime.durations
    for g in table.effects:
        if g.kind.stage == "pre" and len(g.rows):
            rows, params = _due_members(table, g)
            if len(rows):
                pre = _kernels(g.kind.function)[0]
                pre(rows, g.joints, g.joint_data, params, float(table.time), clip, sample_time, durations, lt, lr, ls)


def apply_post_effects(table, dt: float = 0.0) -> None:
    """Run every ``"post"`` effect group on ``world_matrices (n, J, 4, 4)``, then re-propagate.

    For each character and joint ``j`` of a group: ``fn(time, phase, params[r], k, joint_data[k],
    M[j])`` changes the joint's world matrix in place, then only ``j``'s descendants are
    recomputed, ``M[d] = M[parent[d]] @ T(t_d) @ R(q_d) @ S(s_d)`` in increasing index order
    (the group's precomputed descendant list); every other joint is left untouched. A chain-scope
    group calls ``fn(time, phase, params[r], joint_data, joints, M)`` once per character, then
    recomputes the joints below its joints that are not its own.
    """
    clip, sample_time, lt, lr, ls, model = live(table, "apply_post_effects", *_PRE_COLUMNS, "world_matrices")
    rt = table.runtime
    for g in table.effects:
        if g.kind.stage == "post" and len(g.rows):
            rows, params = _due_members(table, g)
            if not len(rows):
                continue
            if g.kind.scope == "chain":
                chain = _kernels(g.kind.function)[2]
                chain(rows, g.joints, g.joint_data, params, float(table.time), clip, sample_time, rt.durations,
                      rt.parents, g.descendants, lt, lr, ls, model)
            else:
                post = _kernels(g.kind.function)[1]
                post(rows, g.joints, g.joint_data, params, float(table.time), clip, sample_time, rt.durations,
                     rt.parents, g.descendant_start, g.descendants, lt, lr, ls, model)


def _due_members(table, group):
    """``(rows, params)`` of the group's characters due this frame (:mod:`systems.update_rate`)."""
    if due_rows(table) is ALL_ROWS:
        return group.rows, group.params
    keep = table.columns["update_due"][group.rows] != 0
    return group.rows[keep], group.params[keep]


@njit(inline="always", **_KERNEL_JIT)
def _phase(clip, sample_time, durations, i):
    c = clip[i, 0]
    if c < 0:
        return 0.0
    d = durations[c]
    if d <= 0.0:
        return 0.0
    return sample_time[i, 0] / d


def _kernels(fn):
    """``(pre, post, chain)`` stage kernels with the effect function ``fn`` compiled in, made once
    per function (each compiled on first use).

    ``fn`` is a constant of each kernel rather than an argument: numba types a function argument
    on every call (16 us per group and frame, measured, more than the work of a small crowd)."""
    kernels = _BY_FUNCTION.get(fn)
    if kernels is None:
        @njit(parallel=True, **_KERNEL_JIT)
        def apply_pre(rows, joints, joint_data, params, time, clip, sample_time, durations, lt, lr, ls):
            for r in prange(rows.shape[0]):
                i = rows[r]
                phase = _phase(clip, sample_time, durations, i)
                for k in range(joints.shape[0]):
                    j = joints[k]
                    fn(time, phase, params[r], k, joint_data[k], lt[i, j], lr[i, j], ls[i, j])

        @njit(parallel=True, **_KERNEL_JIT)
        def apply_post(rows, joints, joint_data, params, time, clip, sample_time, durations, parents, desc_start,
                       desc, lt, lr, ls, model):
            for r in prange(rows.shape[0]):
                i = rows[r]
                phase = _phase(clip, sample_time, durations, i)
                out = model[i]
                for k in range(joints.shape[0]):
                    fn(time, phase, params[r], k, joint_data[k], out[joints[k]])
                    for e in range(desc_start[k], desc_start[k + 1]):
                        d = desc[e]
                        store_product(joint_rows(model, i, parents[d]), local_matrix(lt, lr, ls, i, d), model, i, d)

        @njit(parallel=True, **_KERNEL_JIT)
        def apply_chain(rows, joints, joint_data, params, time, clip, sample_time, durations, parents, below,
                        lt, lr, ls, model):
            for r in prange(rows.shape[0]):
                i = rows[r]
                fn(time, _phase(clip, sample_time, durations, i), params[r], joint_data, joints, model[i])
                for e in range(below.shape[0]):
                    d = below[e]
                    store_product(joint_rows(model, i, parents[d]), local_matrix(lt, lr, ls, i, d), model, i, d)

        kernels = _BY_FUNCTION[fn] = (apply_pre, apply_post, apply_chain)
    return kernels


_BY_FUNCTION = {}  # effect function -> (pre, post, chain) kernels; the kinds of a process are few

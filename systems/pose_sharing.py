"""Pose sharing: characters that play the same clips at the same quantised times share one pose.

A row's ``share_step`` (seconds; 0, the default and a new row's value, means it is never shared)
turns it on. Stage 1b (:func:`share_poses`) rounds each sharing row's layer sample times to a
multiple of its step (at most the clip's duration) and groups the due sharing rows whose blend
inputs are then equal: the same step, and per layer that counts in the blend (a clip and a
weight above 0) the same clip, quantised sample time, weight, blend mode, mask and additive
reference. The first row of each group (its leader) is sampled and blended; the others
(followers) are not (:func:`pose_rows`), and :func:`copy_shared_poses` (stage 3a) gives them
the leader's blended local pose. From there on every row is its own: pre-effects, forward
kinematics, post-effects and skinning run per row, so characters sharing a pose still differ by
their effects and placements. As Unreal's animation sharing, this trades exactness (a pose up to
half a step away in time) for the sampling and blending work of the followers.

Only the blended local pose is copied: a follower's per-layer sampled poses
(``layer_translation`` ...) are not written. The quantised sample times are what the clips are
sampled at and what pre-effects read as the phase.

With no row sharing (the default) nothing here runs and the sampling and blending stages take
their usual rows: results are exactly those of a world that never used this.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._quat import JIT
from .columns import live
from .update_rate import due_rows, row_count, row_of

#: A 64-bit odd multiplier (the golden ratio's) for mixing key fields into a hash.
_MIX = np.uint64(0x9E3779B97F4A7C15)


def share_poses(table, dt: float = 0.0) -> None:
    """Stage 1b: quantise the sharing rows' sample times and choose one leader per shared pose.

    Keeps ``table.shared = (count, pose_rows, followers, leaders)``: the rows to sample and blend
    (in order), and each follower with the row whose pose it takes. Does nothing unless the
    table's ``pose_sharing`` is set (by :meth:`oslecs.World.set_pose_sharing`).
    """
    if not getattr(table, "pose_sharing", False):
        table.shared = None
        return
    cols = live(table, "share_poses", "share_step", "layer_clip", "layer_sample_time", "layer_weight", "layer_blend",
                "layer_mask", "layer_reference")
    due = due_rows(table)
    m = row_count(due, table.count)
    pose = np.empty(m, np.int64)
    followers = np.empty(m, np.int64)
    leaders = np.empty(m, np.int64)
    slots = np.full(_slots(m), -1, np.int64)
    npose, nfollow = _group(due, *cols, table.runtime.durations, slots, pose, followers, leaders)
    table.shared = (table.count, pose[:npose], followers[:nfollow], leaders[:nfollow])


def _current(table):
    """``table.shared`` when :func:`share_poses` wrote it for the table's present rows, else None."""
    shared = getattr(table, "shared", None)
    return shared if shared is not None and shared[0] == table.count else None


def pose_rows(table):
    """The rows sampled and blended this frame: the due rows (:func:`systems.update_rate.due_rows`)
    less the followers of shared poses."""
    shared = _current(table)
    return due_rows(table) if shared is None or len(shared[2]) == 0 else shared[1]


def shared_count(table) -> tuple:
    """``(rows posed, poses sampled)`` in the table's last frame (without sharing: equal)."""
    shared = _current(table)
    posed = row_count(due_rows(table), table.count)
    return (posed, posed) if shared is None else (posed, len(shared[1]))


def copy_shared_poses(table, dt: float = 0.0) -> None:
    """Stage 3a: ``local_translation/rotation/scale`` of each follower := its leader's."""
    shared = _current(table)
    if shared is None or len(shared[2]) == 0:
        return
    lt, lr, ls = live(table, "copy_shared_poses", "local_translation", "local_rotation", "local_scale")
    n = lt.shape[0]
    _copy(shared[2], shared[3], lt.reshape(n, -1), lr.reshape(n, -1), ls.reshape(n, -1))


def _slots(m: int) -> int:
    """A power of two above twice ``m`` (the hash table's load stays under one half)."""
    return 1 << max(4, int(2 * m).bit_length())


@njit(inline="always", **JIT)
def _mix(h, x):
    return (h ^ np.uint64(x)) * _MIX


@njit(inline="always", **JIT)
def _counts(c, w):
    """Whether a layer of clip ``c`` and weight ``w`` counts in the blend (the blend skips it otherwise)."""
    return c >= 0 and not w <= 0.0


@njit(inline="always", **JIT)
def _same(i, j, step, clip, time, weight, blend, mask, reference):
    """Whether rows ``i`` and ``j`` blend equal inputs (their sample times already quantised)."""
    if step[i] != step[j]:
        return False
    for layer in range(clip.shape[1]):
        counts = _counts(clip[i, layer], weight[i, layer])
        if counts != _counts(clip[j, layer], weight[j, layer]):
            return False
        if counts and (clip[i, layer] != clip[j, layer] or time[i, layer] != time[j, layer]
                       or weight[i, layer] != weight[j, layer] or blend[i, layer] != blend[j, layer]
                       or mask[i, layer] != mask[j, layer] or reference[i, layer] != reference[j, layer]):
            return False
    return True


@njit(**JIT)
def _group(due, step, clip, time, weight, blend, mask, reference, durations, slots, pose, followers, leaders):
    # one pass over the due rows, in order; slots: an open-addressing table of leader rows, its
    # size a power of two 2**b above the number of distinct poses, a row's first slot the top b
    # bits of its hash (they depend on every bit of every field; the low bits do not)
    n, layers = clip.shape
    full = slots.shape[0] - 1
    bits = 0
    while (1 << bits) < slots.shape[0]:
        bits += 1
    shift = np.uint64(64 - bits)
    npose = nfollow = 0
    for k in range(row_count(due, n)):
        i = row_of(due, k)
        s = step[i]
        if not s > 0.0:  # not shared
            pose[npose] = i
            npose += 1
            continue
        h = _mix(np.uint64(0), np.int64(s * 1e9))
        for layer in range(layers):
            c = clip[i, layer]
            if c < 0:
                h = _mix(h, 0)
                continue
            t = min(np.floor(time[i, layer] / s + 0.5) * s, max(durations[c], 0.0))
            time[i, layer] = t
            if not _counts(c, weight[i, layer]):  # sampled at t if it leads, but not part of the pose
                h = _mix(h, 0)
                continue
            h = _mix(h, c + 1)
            h = _mix(h, np.int64(t / s * 16.0 + 0.5))
            h = _mix(h, np.int64(weight[i, layer] * 1048576.0))
            h = _mix(h, (blend[i, layer] + 1) * 1000003 + mask[i, layer] * 1009 + reference[i, layer])
        at = np.int64(h >> shift)
        while True:
            j = slots[at]
            if j < 0:
                slots[at] = i
                pose[npose] = i
                npose += 1
                break
            if _same(i, j, step, clip, time, weight, blend, mask, reference):
                followers[nfollow] = i
                leaders[nfollow] = j
                nfollow += 1
                break
            at = (at + 1) & full
    return npose, nfollow


@njit(parallel=True, **JIT)
def _copy(followers, leaders, lt, lr, ls):
    # rows flattened to (n, J * 3 | 4 | 3): contiguous copies the compiler vectorises
    for k in prange(followers.shape[0]):
        i, j = followers[k], leaders[k]
        for e in range(lt.shape[1]):
            lt[i, e] = lt[j, e]
            ls[i, e] = ls[j, e]
        for e in range(lr.shape[1]):
            lr[i, e] = lr[j, e]

"""Rigid bone attachments: props that follow a joint of another character, and the frame order they need.

A prop is any character (a static mesh from :mod:`oslecs.props`, or an animated model of its own);
attaching it to a joint of a parent character makes its placement, every frame,

    placement[prop] = joint_world_matrices(parent)[joint] @ offset

computed after the parent's table has run its whole pipeline (post-effects included) and before
the prop's table runs its own, so the prop's animation, skinning and any props attached to it
see this frame's position. Attachments are components: an :class:`AttachmentGroup` per (parent
model, prop model) pair holds them as arrays, and one kernel places every prop of a group.

Rules (each an :class:`~oslecs.errors.ApiError` at :meth:`~AttachmentControl.attach` time):
the props are characters of one model and the parents of one model (a parent may carry several
props); the models must not form a cycle (a model carrying itself, or A carrying B carrying A);
a joint that is not there is named with the closest joint names. Attaching a prop that is
already attached moves it to its new parent.

Despawning a prop removes its attachment. Despawning a parent detaches its props, which stay
where they were (their last placement) and keep playing; despawn them too if they should go.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike

from systems.schedule import REPOSE

from .errors import ApiError

#: The stages a placement change affects: forward kinematics onwards (the local pose stays valid).


class AttachmentGroup:
    """Props of one model attached to joints of parents of one model (struct of arrays).

    Attributes
    ----------
    parent_model, prop_model : Model
    props : (n,) int64
        Entity ids of the props (each at most once in the world).
    parents : (n,) int64
        Entity id of each prop's parent.
    joints : (n,) int32
        Joint index (in the parent's skeleton) each prop follows.
    offsets : (n, 4, 4) float32
        Transform of each prop in its joint's frame (affine, parent units).
    """

    def __init__(self, parent_model, prop_model):
        self.parent_model, self.prop_model = parent_model, prop_model
        self.props = np.zeros(0, np.int64)
        self.parents = np.zeros(0, np.int64)
        self.joints = np.zeros(0, np.int32)
        self.offsets = np.zeros((0, 4, 4), np.float32)

    def __len__(self) -> int:
        return len(self.props)

    def __repr__(self):
        return f"AttachmentGroup({self.prop_model.name!r} on {self.parent_model.name!r}, {len(self)} props)"

    def _append(self, props, parents, joints, offsets) -> None:
        self.props = np.concatenate([self.props, props])
        self.parents = np.concatenate([self.parents, parents])
        self.joints = np.concatenate([self.joints, joints]).astype(np.int32)
        self.offsets = np.ascontiguousarray(np.concatenate([self.offsets, offsets]), dtype=np.float32)

    def _keep(self, mask) -> None:
        self.props, self.parents, self.joints = self.props[mask], self.parents[mask], self.joints[mask]
        self.offsets = np.ascontiguousarray(self.offsets[mask])


def place_props(parent_matrices, parent_rows, joints, offsets, prop_rows, placement) -> None:
    """``placement[prop_rows[r]] = parent_matrices[parent_rows[r], joints[r]] @ offsets[r]`` for every r.

    Parameters
    ----------
    parent_matrices : (N, J, 4, 4) float32, the parent table's ``world_matrices``
    parent_rows, prop_rows : (n,) int64; prop rows are distinct
    joints : (n,) int32
    offsets : (n, 4, 4) float32
    placement : (M, 4, 4) float32, the prop table's ``placement`` column, written in place
    """
    if len(prop_rows):
        _place(parent_matrices, parent_rows, joints, offsets, prop_rows, placement)


@njit(parallel=True, cache=True, nogil=True)
def _place(parent_matrices, parent_rows, joints, offsets, prop_rows, placement):
    for r in prange(prop_rows.shape[0]):
        m = parent_matrices[parent_rows[r], joints[r]]
        o = offsets[r]
        out = placement[prop_rows[r]]
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += float(m[i, k]) * float(o[k, j])
                out[i, j] = acc


class AttachmentControl:
    """Methods of :class:`oslecs.World` that attach props to joints (mixed into World)."""

    def attach(self, prop_ids: ArrayLike, parent_ids: ArrayLike, joint: str | int,
               offset: ArrayLike | None = None) -> AttachmentGroup | None:
        """Attach the characters ``prop_ids`` rigidly to joint ``joint`` of ``parent_ids``.

        Parameters
        ----------
        prop_ids : (n,) int
            Characters of one model (the props; each listed once).
        parent_ids : (n,) or (1,) int
            Characters of one other model; one parent is shared by every prop.
        joint : str or int
            Joint of the parent model (a name, or an index).
        offset : (4, 4) or (n, 4, 4) array, optional
            Affine transform of each prop in the joint's frame, in the parent's units (the
            joint's world matrix includes the parent's placement scale); identity by default.

        Returns the :class:`AttachmentGroup` now holding them. The props are placed at once
        (their pose, and that of anything attached to them, is consistent right away) and
        follow the joint from every :meth:`step` on.
        """
        props, prop_table = self._attach_ids(prop_ids, "attach: prop_ids", unique=True)
        if not len(props):
            return None
        parents, parent_table = self._attach_ids(parent_ids, "attach: parent_ids", unique=False)
        n = len(props)
        if len(parents) == 1:
            parents = np.repeat(parents, n)
        elif len(parents) != n:
            raise ApiError(f"attach: {n} props but {len(parents)} parents; give one parent per prop, or one for all")
        parent_model, prop_model = parent_table.model, prop_table.model
        j = parent_model.skeleton.joint(joint, f"attach: joint (model {parent_model.name!r})")
        offsets = _offsets(offset, n)
        path = self._model_path(prop_model, parent_model)
        if path is not None:
            chain = " carries ".join(repr(m.name) for m in [parent_model, *path])
            raise ApiError(f"attach: {chain}: attachments between models must not form a cycle "
                           "(a model's table runs after its parents' tables)")
        self._remove_attachments(props)
        group = self._attachments.get((id(parent_model), id(prop_model)))
        if group is None:
            group = self._attachments[(id(parent_model), id(prop_model))] = AttachmentGroup(parent_model, prop_model)
        group._append(props, parents, np.full(n, j, np.int32), offsets)
        self._repose(prop_model)
        return group

    def detach(self, prop_ids: ArrayLike) -> None:
        """Detach the props ``prop_ids``: they stay where they are now and no longer follow a joint."""
        props = self._check_ids(prop_ids)
        attached = self.parent_of(props) >= 0
        if not attached.all():
            raise ApiError(f"detach: entity {int(props[~attached][0])} is not attached to anything")
        self._remove_attachments(props)

    def parent_of(self, ids: ArrayLike) -> np.ndarray:
        """``(n,) int64`` entity each of ``ids`` is attached to, or -1 where it is not attached."""
        ids = self._check_ids(ids)
        out = np.full(len(ids), -1, np.int64)
        for g in self._attachments.values():
            hit = np.isin(ids, g.props)
            if hit.any():
                order = np.argsort(g.props)
                out[hit] = g.parents[order[np.searchsorted(g.props[order], ids[hit])]]
        return out

    def attachment_groups(self) -> list:
        """Every :class:`AttachmentGroup` of the world, in frame order of their prop models."""
        rank = {id(t.model): k for k, t in enumerate(self._frame_order())}
        return sorted(self._attachments.values(), key=lambda g: rank[id(g.prop_model)])

    # -- the frame ---------------------------------------------------------------------------
    def _frame_order(self) -> list:
        """Tables in an order where every parent model runs before the models it carries.

        A topological order of the model graph; among tables free to run, the one created
        first goes first, so a world without attachments keeps its table order.
        """
        tables = self._table_list
        if not self._attachments:
            return tables
        slot = {id(t.model): k for k, t in enumerate(tables)}
        incoming = [set() for _ in tables]
        for g in self._attachments.values():
            incoming[slot[id(g.prop_model)]].add(slot[id(g.parent_model)])
        order, done = [], set()
        while len(order) < len(tables):
            k = next(k for k in range(len(tables)) if k not in done and incoming[k] <= done)
            order.append(tables[k])
            done.add(k)
        return order

    def _place_props(self, table) -> None:
        """Write the placement of every prop of ``table`` from its parent's current joint matrices."""
        rows_of = self._entities.row
        for g in self._attachments.values():
            if g.prop_model is table.model and len(g):
                parent = self._tables[id(g.parent_model)]
                place_props(parent.columns["world_matrices"], rows_of[g.parents], g.joints, g.offsets,
                            rows_of[g.props], table.columns["placement"])

    def _repose(self, model) -> None:
        """Re-place and re-pose ``model``'s table and every table it carries, now (between frames)."""
        affected = {id(model)}
        for table in self._frame_order():
            if id(table.model) not in affected and not any(
                    id(g.parent_model) in affected and g.prop_model is table.model for g in self._attachments.values()):
                continue
            affected.add(id(table.model))
            if table.count:
                self._place_props(table)
                table.due = None  # between frames: every row, the held ones with their held local pose
                table.shared = None  # and each row skinned on its own (none drawn from another's mesh)
                for stage in REPOSE:
                    stage.run(table, 0.0)

    # -- structure ---------------------------------------------------------------------------
    def _attach_ids(self, ids, what, unique):
        raw = np.asarray(ids)
        if raw.ndim == 0:
            raw = raw.reshape(1)
        if raw.ndim != 1:
            raise ApiError(f"{what}: expected a 1-D array of entity ids, got shape {raw.shape}")
        try:
            checked = self._check_ids(raw if unique else np.unique(raw))
        except ApiError as e:
            raise ApiError(f"{what}: {e.args[0]}") from None
        if not len(checked):
            return checked, None
        slots = np.unique(self._entities.slot[checked])
        if len(slots) != 1:
            names = ", ".join(repr(self._table_list[int(s)].model.name) for s in slots)
            raise ApiError(f"{what}: expected characters of one model, got characters of {names}")
        return raw.astype(np.int64), self._table_list[int(slots[0])]

    def _model_path(self, start, goal):
        """Models from ``start`` to ``goal`` along 'carries' edges (start excluded), or None."""
        edges = {}
        for g in self._attachments.values():
            if len(g):
                edges.setdefault(id(g.parent_model), []).append(g.prop_model)
        frontier, came = [start], {id(start): None}
        while frontier:
            m = frontier.pop(0)
            if m is goal:
                path = []
                while m is not None:
                    path.append(m)
                    m = came[id(m)]
                return path[::-1]
            for nxt in edges.get(id(m), []):
                if id(nxt) not in came:
                    came[id(nxt)] = m
                    frontier.append(nxt)
        return None

    def _remove_attachments(self, props) -> None:
        for key, g in list(self._attachments.items()):
            g._keep(~np.isin(g.props, props))
            if not len(g):
                del self._attachments[key]

    def _prune_attachments(self) -> None:
        """After a despawn: drop attachments whose prop or parent is gone."""
        alive = self._entities.alive
        for key, g in list(self._attachments.items()):
            g._keep(alive(g.props) & alive(g.parents))
            if not len(g):
                del self._attachments[key]


def _offsets(offset, n) -> np.ndarray:
    if offset is None:
        return np.broadcast_to(np.eye(4, dtype=np.float32), (n, 4, 4)).copy()
    o = np.asarray(offset, dtype=np.float64)
    if o.shape == (4, 4):
        o = np.broadcast_to(o, (n, 4, 4))
    if o.shape != (n, 4, 4) or not np.all(np.isfinite(o)):
        raise ApiError(f"attach: offset: expected a finite (4, 4) or ({n}, 4, 4) array, got shape {o.shape}")
    if not np.allclose(o[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise ApiError("attach: offset: expected affine transforms (last row 0 0 0 1)")
    return np.ascontiguousarray(o, dtype=np.float32)

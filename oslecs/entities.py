"""The entity registry of a World: each entity id's table and row, ids handed out once, in order."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import ApiError

_MIN_SIZE = 16


class Entities:
    """Entity ids to ``(table slot, row)``; a dead id (despawned) has slot -1.

    Attributes
    ----------
    slot, row : (size,) int64
        The table slot (an index into the World's tables) and the row of each id below ``size``.
    next_id : int
        The id the next spawned entity gets.
    """

    def __init__(self):
        self.slot = np.zeros(0, np.int64)
        self.row = np.zeros(0, np.int64)
        self.next_id = 0

    def new(self, count: int, slot: int, start: int) -> np.ndarray:
        """Ids for ``count`` new entities in rows ``start:start + count`` of table ``slot``."""
        ids = np.arange(self.next_id, self.next_id + count, dtype=np.int64)
        self.next_id += count
        if self.next_id > len(self.slot):
            size = max(self.next_id, 2 * len(self.slot), _MIN_SIZE)
            for name in ("slot", "row"):
                old = getattr(self, name)
                arr = np.full(size, -1, np.int64)
                arr[: len(old)] = old
                setattr(self, name, arr)
        self.slot[ids] = slot
        self.row[ids] = np.arange(start, start + count)
        return ids

    def alive(self, ids: ArrayLike) -> np.ndarray:
        """``(n,) bool``: which of the integer ``ids`` are live entities (never spawned: False)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        out = (ids >= 0) & (ids < self.next_id)
        out[out] = self.slot[ids[out]] >= 0
        return out

    def check(self, ids: ArrayLike, unique: bool = True) -> np.ndarray:
        """``ids`` as ``(n,) int64`` live entity ids (each once, with ``unique``); ApiError naming
        the first bad one."""
        ids = np.asarray(ids)
        if ids.ndim == 0:
            ids = ids.reshape(1)
        if ids.size == 0:
            return ids.astype(np.int64)
        if ids.dtype.kind not in "iu":
            raise ApiError(f"ids: expected integer entity ids, got dtype {ids.dtype}")
        ids = ids.astype(np.int64)
        bad = ~self.alive(ids)
        if bad.any():
            raise ApiError(f"ids: entity {int(ids[bad][0])} does not exist (never spawned or despawned)")
        if unique and len(np.unique(ids)) != len(ids):
            raise ApiError("ids: an entity is listed twice")
        return ids

    def kill(self, ids: np.ndarray) -> None:
        """Mark live ``ids`` dead."""
        self.slot[ids] = -1

"""Upper bounds on what a run may ask for, and the memory a crowd needs.

The bounds are far above any scene that renders in reasonable time, and low enough that a typo
(a count of 10,000,000 for 1,000, a resolution of 64000) is refused with a message instead of
exhausting the machine. Every one is documented in README.md ("Limits").
"""

from __future__ import annotations

import os

import numpy as np

from systems.columns import column_specs

from .errors import ApiError, ResourceError

#: Pixels per side of a rendered frame (the usual GL renderbuffer limit; llvmpipe's is 16384).
MAX_SIDE = 16384
#: Frames of one run (9.3 hours at 30 frames per second).
MAX_FRAMES = 1_000_000
#: Animation layers per character.
MAX_LAYERS = 64
#: Largest magnitude of a number in a scene file or a model file: the world computes in float32,
#: and products of two such numbers stay finite there (1e30 < 3.4e38).
MAX_MAGNITUDE = 1e15

_GIB = 1 << 30


def format_bytes(n: float) -> str:
    """``82.1 KiB``, ``7.75 GiB``: bytes as a person reads them."""
    for unit, size in (("TiB", 1 << 40), ("GiB", _GIB), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            value = n / size
            return f"{value:.3g} {unit}" if value < 1000 else f"{value:.0f} {unit}"
    return f"{int(n)} bytes"


def parse_bytes(text: str) -> int:
    """``"8G"``, ``"512M"``, ``"2.5GiB"``, ``"1000000"`` -> bytes; ValueError on anything else."""
    t = str(text).strip().upper().removesuffix("B").removesuffix("I")
    scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}.get(t[-1:], 1)
    value = float(t[:-1] if scale > 1 else t)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(text)
    return int(value * scale)


def available_memory() -> int:
    """Bytes this process can still allocate without swapping: the system's available memory,
    lowered by a cgroup (container) limit when there is one."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return 1 << 62  # unknown: no limit
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit) as f:
                text = f.read().strip()
            if text != "max" and int(text) < 1 << 60:
                with open(usage) as f:
                    avail = min(avail, int(text) - int(f.read().strip()))
            break
        except (OSError, ValueError):
            continue
    return max(avail, 0)


def row_bytes(layers: int, joints: int, vertices: int, level_vertices: int = 0, morphs: int = 0) -> int:
    """Bytes of one character's row in a model table: every column of systems.columns plus its
    entity id."""
    return 8 + spec_bytes(column_specs(layers, joints, vertices, level_vertices, morphs))


def spec_bytes(specs: dict) -> int:
    """Bytes of one row of the columns ``specs`` (name -> (shape, dtype, initial value))."""
    return sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize for shape, dtype, _ in specs.values())


class MemoryBudget:
    """A memory limit for allocations.

    With ``limit`` (bytes), what is in use (``in_use()``) plus a new allocation must fit in it;
    without, each new allocation must fit in the memory the machine has available when it is made.
    """

    def __init__(self, limit: int | None = None, in_use=None):
        if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit <= 0):
            raise ApiError(f"max_memory: expected a positive number of bytes, got {limit!r}")
        self.limit = None if limit is None else int(limit)
        self.in_use = in_use

    def check(self, need: int, what: str) -> None:
        """Raise :class:`ResourceError` when a new allocation of ``need`` bytes does not fit;
        ``what`` names what it is for (a count, a model)."""
        if self.limit is None:
            limit, where = available_memory(), "the memory available on this machine"
            used = 0
        else:
            limit, where = self.limit, "the limit set"
            used = self.in_use() if self.in_use is not None else 0
        if used + need > limit:
            held = f" beside the {format_bytes(used)} in use" if used else ""
            raise ResourceError(f"{what}: about {format_bytes(need)} needed{held}, more than {where} "
                                f"({format_bytes(limit)}); use fewer, or set a higher limit "
                                f"(oslecs run --max-memory, World(max_memory=...))")

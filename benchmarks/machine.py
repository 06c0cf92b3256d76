"""What a benchmark ran on: memory bandwidth (STREAM-style fills and copies), the CPU, numba's
threads and compile target, the load and the hypervisor's steal."""

from __future__ import annotations

import os
import platform
import subprocess
import time

import numpy as np
from numba import njit, prange

from systems._simd import WIDTH, address, store_fence, store_line


@njit(parallel=True, cache=True, nogil=True)
def _fill(a, value):
    for i in prange(a.shape[0]):
        a[i] = value


@njit(parallel=True, cache=True, nogil=True)
def _fill_streaming(a, value):
    """``a[:] = value`` with non-temporal 64-byte stores on x86 CPUs with AVX2 (the stores the
    skinning stage uses for large outputs: they do not read the line first)."""
    head = min(((-(address(a) >> 2)) & (WIDTH - 1)), a.shape[0])
    for i in range(head):
        a[i] = value
    lines = (a.shape[0] - head) // WIDTH
    for k in prange(lines):
        store_line(a, head + WIDTH * k, value)
    for i in range(head + WIDTH * lines, a.shape[0]):
        a[i] = value
    store_fence()


@njit(parallel=True, cache=True, nogil=True)
def _copy(src, dst):
    for i in prange(src.shape[0]):
        dst[i] = src[i]


def stream(megabytes: float = 256, repeats: int = 10) -> dict:
    """STREAM-style bandwidth in GB/s (medians): numba fill (bytes written), the same with
    non-temporal stores (bytes written; ordinary stores on CPUs other than x86 with AVX2), numba and
    numpy copy (bytes read + written, as STREAM counts them; a plain store also reads the line
    first)."""
    n = int(megabytes * 1e6 / 4)
    a = np.ones(n, np.float32)
    b = np.zeros(n, np.float32)
    _fill(b, 2.0)
    _fill_streaming(b, np.float32(2.0))
    _copy(a, b)
    runs = {"numba_fill": (lambda: _fill(b, 3.0), 4 * n),
            "numba_fill_nontemporal": (lambda: _fill_streaming(b, np.float32(3.0)), 4 * n),
            "numba_copy": (lambda: _copy(a, b), 8 * n),
            "numpy_copy": (lambda: np.copyto(b, a), 8 * n)}
    samples = {k: [] for k in runs}
    for _ in range(repeats):
        for k, (f, _nbytes) in runs.items():
            t0 = time.perf_counter()
            f()
            samples[k].append(time.perf_counter() - t0)
    out = {k + "_GBps": runs[k][1] / float(np.median(v)) / 1e9 for k, v in samples.items()}
    out["megabytes"] = megabytes
    return out


def _numba_threads():
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        layer = numba.config.THREADING_LAYER
    return {"threads": numba.get_num_threads(), "layer": layer}


def _cpu_times():
    """``(steal, total)`` jiffies of all CPUs from /proc/stat (Linux), None elsewhere."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    if len(fields) < 8:
        return None
    return fields[7], sum(fields[:8])  # user nice system idle iowait irq softirq steal


def steal_fraction(start, end):
    """Share of the CPU time between two :func:`_cpu_times` readings that the hypervisor gave to
    other guests (a virtual machine's "steal"): a slow run shows up here. None where unknown."""
    if start is None or end is None or end[1] <= start[1]:
        return None
    return (end[0] - start[0]) / (end[1] - start[1])


def _load():
    """The 1-minute load average (other work on the machine shows up here), None where unknown."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor()


def machine() -> dict:
    """The platform, CPU, numba's compile target and threads, and Python's version."""
    return {"platform": platform.platform(), "cpu": _cpu_model(), "cpus": os.cpu_count(), **_code_target(),
            "python": platform.python_version(), "numba_threads": _numba_threads()}


def _code_target() -> dict:
    """What numba compiles for: LLVM's name of the CPU (``znver3``, ``znver4``, ``skylake-avx512``:
    "AMD EPYC" alone names both Zen 3 and Zen 4) and the widest vector instructions the kernels use
    (systems._simd: AVX-512 registers hold a block's 16 lanes, AVX2 two halves)."""
    import llvmlite.binding as llvm
    import numba
    from numba.core.registry import cpu_target

    from systems._simd import _features

    flags = _features(cpu_target.target_context)  # what the kernels see (NUMBA_CPU_FEATURES included)
    vector = "AVX-512" if flags.get("avx512f") else "AVX2" if flags.get("avx2") else "no AVX2"
    return {"cpu_target": numba.config.CPU_NAME or llvm.get_host_cpu_name(), "vector_isa": vector}

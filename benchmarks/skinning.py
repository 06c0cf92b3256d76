"""The skin stage's methods side by side (``oslecs bench --skinning``): linear blend skinning and
dual quaternions (``Model.skinning``) on the same posed crowds, measured alternately in one run."""

from __future__ import annotations

import time

import numpy as np

from .machine import machine
from .workloads import load_asset

SKINNING_SIZES = (100, 1000, 10000)


def _models():
    """``[(name, model, clip)]``: the procedural humanoid, and CesiumMan when the shared assets are there."""
    from oslecs.humanoid import humanoid

    out = [("procedural humanoid", humanoid(), "walk")]
    cesium = load_asset("gltf/khronos/CesiumMan.glb")
    if cesium is not None:
        out.append(("CesiumMan", cesium, "animation_0"))
    return out


def _posed(model, n, clip):
    from oslecs import World

    world = World()
    world.spawn(model, n, clip=clip, time=np.linspace(0, 1, n))
    world.step(0.0)
    return world.table(model)


def stage(model, n, clip, frames: int = 20, warmup: int = 3) -> dict:
    """Median ms of the skin stage for ``n`` characters of ``model``, each method, alternating frames."""
    from oslecs.model import with_skinning
    from systems.skinning import skin_meshes

    tables = {m: _posed(with_skinning(model, m), n, clip) for m in ("linear", "dual_quaternion")}
    times = {m: [] for m in tables}
    for f in range(warmup + frames):
        for m, table in tables.items():
            start = time.perf_counter()
            skin_meshes(table)
            if f >= warmup:
                times[m].append(time.perf_counter() - start)
    lbs, dq = (float(np.median(times[m]) * 1e3) for m in ("linear", "dual_quaternion"))
    ratio = float(np.median(np.array(times["dual_quaternion"]) / np.array(times["linear"])))
    return {"characters": n, "vertices": model.mesh.num_vertices, "linear_ms": lbs, "dual_quaternion_ms": dq,
            "ratio": ratio, "dual_quaternion_ns_per_vertex": dq * 1e6 / (n * model.mesh.num_vertices)}


def bench_skinning(sizes=SKINNING_SIZES, *, frames: int = 20, warmup: int = 3) -> dict:
    start = time.perf_counter()
    rows = [{"model": name, **stage(model, n, clip, frames, warmup)}
            for name, model, clip in _models() for n in sizes]
    return {"benchmark": "skinning", "machine": machine(), "frames": frames, "warmup": warmup, "rows": rows,
            "seconds": round(time.perf_counter() - start, 1)}


def format_skinning(report: dict) -> str:
    lines = ["| model | characters | vertices | linear blend ms | dual quaternion ms | ratio (paired) | DQ ns/vertex |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        lines.append(f"| {r['model']} | {r['characters']:,} | {r['vertices']:,} | {r['linear_ms']:.2f} | "
                     f"{r['dual_quaternion_ms']:.2f} | {r['ratio']:.2f}x | {r['dual_quaternion_ns_per_vertex']:.2f} |")
    return "\n".join(lines)

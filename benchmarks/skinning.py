"""The skin stage's methods side by side (``oslecs bench --skinning``): linear blend skinning and
dual quaternions (``Model.skinning``) on the same posed crowds, measured alternately in one run;
and the cost of morph targets (the skin stage with every target weighted against none)."""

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


def _morph_models():
    """``[(name, model, clip)]`` with morph targets: the humanoid with 8 synthetic targets (each moving
    400 vertices), and three.js's Horse (15 targets) when the shared assets are there."""
    import dataclasses

    from oslecs.humanoid import humanoid
    from oslecs.morph import MorphTargets

    base = humanoid()
    rng = np.random.default_rng(0)
    moved = [np.sort(rng.choice(base.mesh.num_vertices, 400, replace=False)) for _ in range(8)]
    morphs = MorphTargets(names=tuple(f"t{k}" for k in range(8)), defaults=np.zeros(8), joints=np.zeros(8),
                          offsets=np.arange(9) * 400, vertices=np.concatenate(moved),
                          positions=rng.normal(size=(3200, 3)) * 0.01, normals=np.zeros((3200, 3)))
    out = [("humanoid + 8 targets", dataclasses.replace(base, mesh=dataclasses.replace(base.mesh, morphs=morphs)),
            "walk")]
    horse = load_asset("gltf/threejs_morph/Horse.glb")
    if horse is not None:
        out.append(("Horse", horse, None))
    return out


def morph_stage(name, model, clip, n, frames: int = 20, warmup: int = 3) -> dict:
    """Median ms of the skin stage for ``n`` characters with no morph weight set and with every
    target at 0.5 (alternating frames), and the cost per target and character."""
    from oslecs import World
    from systems.skinning import skin_meshes

    names = model.mesh.morphs.names
    tables = {}
    for active in (False, True):
        world = World()
        ids = world.spawn(model, n, clip=clip, time=np.linspace(0, 1, n))
        world.set_morph_weights(ids, {m: 0.5 if active else 0.0 for m in names})
        world.step(0.0)
        tables[active] = (world, world.table(model))
    times = {k: [] for k in tables}
    for f in range(warmup + frames):
        for k, (_, table) in tables.items():
            start = time.perf_counter()
            skin_meshes(table)
            if f >= warmup:
                times[k].append(time.perf_counter() - start)
    off, on = (float(np.median(times[k]) * 1e3) for k in (False, True))
    return {"model": name, "characters": n, "targets": len(names), "moved_vertices": len(model.mesh.morphs.touched()),
            "vertices": model.mesh.num_vertices, "weights_zero_ms": off, "all_targets_ms": on,
            "us_per_target_and_character": (on - off) * 1e3 / (len(names) * n)}


def bench_skinning(sizes=SKINNING_SIZES, *, frames: int = 20, warmup: int = 3) -> dict:
    start = time.perf_counter()
    rows = [{"model": name, **stage(model, n, clip, frames, warmup)}
            for name, model, clip in _models() for n in sizes]
    morph = [morph_stage(name, model, clip, n, frames, warmup) for name, model, clip in _morph_models()
             for n in sizes]
    return {"benchmark": "skinning", "machine": machine(), "frames": frames, "warmup": warmup, "rows": rows,
            "morph": morph, "seconds": round(time.perf_counter() - start, 1)}


def format_skinning(report: dict) -> str:
    lines = ["| model | characters | vertices | linear blend ms | dual quaternion ms | ratio (paired) | DQ ns/vertex |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        lines.append(f"| {r['model']} | {r['characters']:,} | {r['vertices']:,} | {r['linear_ms']:.2f} | "
                     f"{r['dual_quaternion_ms']:.2f} | {r['ratio']:.2f}x | {r['dual_quaternion_ns_per_vertex']:.2f} |")
    lines += ["", "| morph model | characters | targets | vertices moved / all | weights 0 ms | every target 0.5 ms "
              "| us per target and character |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in report.get("morph", []):
        lines.append(f"| {r['model']} | {r['characters']:,} | {r['targets']} | {r['moved_vertices']:,} / "
                     f"{r['vertices']:,} | {r['weights_zero_ms']:.2f} | {r['all_targets_ms']:.2f} | "
                     f"{r['us_per_target_and_character']:.2f} |")
    return "\n".join(lines)

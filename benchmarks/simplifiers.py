"""Mesh simplifiers compared for mesh levels (``python -m benchmarks.simplifiers``; oslecs.lod uses
fast-simplification): time to reach 1/4 and 1/16 of a model's triangles, and the distance of the
original vertices to the result's surface (max and mean, per cent of the mesh's height; a
brute-force numpy measure, so the same for every library). Each primitive welded by position and
simplified alone, as oslecs.lod does. Only the libraries installed are run: fast-simplification
(a dependency), pyfqmr, pymeshlab (``pip install pyfqmr pymeshlab``).

What the numbers do not show: only fast-simplification returns the collapses (which original
vertex went where), which is how a level keeps each vertex's skin weights; pyfqmr returns new
points only; pymeshlab keeps UVs (wedge texture coordinates) but no per-vertex weights.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .machine import machine
from .workloads import load_asset

MODELS = ("gltf/khronos/CesiumMan.glb", "gltf/khronos/Fox.glb", "gltf/mixamo/Soldier.glb",
          "gltf/reexported/BrainStem.glb")
RATIOS = (0.25, 1 / 16)


def _fast_simplification(points, tris, target):
    import fast_simplification

    p, t = fast_simplification.simplify(points, tris, target_count=target, preserve_border=True)
    return np.asarray(p), np.asarray(t)


def _pyfqmr(points, tris, target):
    import pyfqmr

    s = pyfqmr.Simplify()
    s.setMesh(points, tris)
    s.simplify_mesh(target_count=target, preserve_border=True, verbose=False)
    p, t, _ = s.getMesh()
    return np.asarray(p), np.asarray(t)


def _pymeshlab(points, tris, target):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(points, tris))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target), preserveboundary=True)
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix()), np.asarray(m.face_matrix())


LIBRARIES = {"fast-simplification": ("fast_simplification", _fast_simplification),
             "pyfqmr": ("pyfqmr", _pyfqmr), "pymeshlab": ("pymeshlab", _pymeshlab)}


def _distances(points, verts, tris):
    """Distance of each point to the nearest triangle (brute force, chunks of points)."""
    from tests.test_lod import _distance_to_triangles

    a, b, c = (np.asarray(verts, np.float64)[tris[:, k]] for k in range(3))
    out = [_distance_to_triangles(points[i:i + 64], a, b, c) for i in range(0, len(points), 64)]
    return np.concatenate(out) if out else np.zeros(0)


def compare(models=MODELS, ratios=RATIOS, repeat: int = 3) -> dict:
    import importlib.util

    rows = []
    for rel in models:
        model = load_asset(rel)
        if model is None:
            continue
        mesh = model.mesh
        height = float(np.ptp(mesh.positions, axis=0).max())
        for name, (module, run) in LIBRARIES.items():
            if importlib.util.find_spec(module) is None:
                continue
            for ratio in ratios:
                seconds, errors = 0.0, []
                for prim in mesh.primitives:
                    pts = np.asarray(mesh.positions[prim.vertex_start:prim.vertex_start + prim.vertex_count],
                                     np.float64)
                    _, first, weld = np.unique(pts, axis=0, return_index=True, return_inverse=True)
                    wp, wt = pts[first], weld.reshape(-1)[np.asarray(prim.triangles, np.int64)]
                    target = max(12, int(round(ratio * len(wt))))
                    best = np.inf
                    for _ in range(repeat):
                        t0 = time.perf_counter()
                        verts, tris = run(wp, wt, target)
                        best = min(best, time.perf_counter() - t0)
                    seconds += best
                    sample = wp[:: max(1, len(wp) // 1500)]
                    if len(tris):
                        errors.append(_distances(sample, verts, np.asarray(tris, np.int64)))
                d = np.concatenate(errors) if errors else np.zeros(1)
                rows.append({"model": rel.split("/")[-1], "library": name, "ratio": ratio,
                             "triangles": mesh.num_triangles, "ms": 1e3 * seconds,
                             "max_error_pct": 100 * float(d.max()) / height,
                             "mean_error_pct": 100 * float(d.mean()) / height})
                print(f"  {rows[-1]['model']:>16} {name:>20} 1/{round(1 / ratio)}: {rows[-1]['ms']:7.1f} ms, "
                      f"max {rows[-1]['max_error_pct']:.2f} %, mean {rows[-1]['mean_error_pct']:.3f} %", flush=True)
    return {"benchmark": "simplifiers", "machine": machine(), "rows": rows}


def format_compare(report: dict) -> str:
    lines = ["| model | library | triangles kept | ms | max error (% of height) | mean error (%) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in report["rows"]:
        lines.append(f"| {r['model']} | {r['library']} | 1/{round(1 / r['ratio'])} | {r['ms']:.1f} | "
                     f"{r['max_error_pct']:.2f} | {r['mean_error_pct']:.3f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    report = compare()
    out = Path(__file__).with_name("results") / "simplifiers.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    print(format_compare(report))
    print(f"written to {out}")

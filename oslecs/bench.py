"""The benchmark harness: median time per stage per frame, at several crowd sizes."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from .errors import ApiError

DEFAULT_SIZES = (1, 100, 1000, 4000)


def default_model_path() -> Path | None:
    """Fox.glb from the shared assets (two locomotion clips), when that folder is there."""
    root = os.environ.get("OSLECS_ASSETS")
    candidates = [Path(root)] if root else []
    candidates.append(Path(__file__).resolve().parents[1].parent / "shared" / "assets")
    for base in candidates:
        path = base / "gltf" / "khronos" / "Fox.glb"
        if path.is_file():
            return path
    return None


def add_arguments(p) -> None:
    p.add_argument("--model", help="model file (default: Fox.glb from the shared assets)")
    p.add_argument("--clips", nargs="+", metavar="CLIP",
                   help="clips of the two blended layers (default: the model's first two, or its first twice)")
    p.add_argument("--sizes", nargs="+", type=int, default=list(DEFAULT_SIZES), metavar="N",
                   help="crowd sizes (default: %(default)s)")
    p.add_argument("--frames", type=int, default=60, help="measured frames per size (default: %(default)s)")
    p.add_argument("--warmup", type=int, default=5, help="unmeasured frames first (default: %(default)s)")
    p.add_argument("--out", default="benchmarks/results/pipeline.json", help="JSON output (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)


def bench_pipeline(model, sizes, *, clips=None, frames=60, warmup=5, dt=1 / 30, seed=0) -> dict:
    """Time each stage of :data:`systems.schedule.FRAME` for crowds of ``model``.

    Every character plays two layers (``clips[0]`` weight 0.6, ``clips[1]`` weight 0.4) with its
    own random time offsets and speeds in [0.8, 1.2]. Returns a JSON-ready dict.
    """
    from systems.schedule import FRAME

    from .world import World

    names = list(model.clips)
    if clips is None:
        clips = names[:2] if len(names) >= 2 else names[:1] * 2
    if len(clips) != 2 or not all(c in model.clips for c in clips):
        raise ApiError(f"bench: need two clip names of {model.name!r}, got {clips}; its clips: {names}")
    rng = np.random.default_rng(seed)
    results = []
    for n in sizes:
        world = World(layers=2)
        ids = world.spawn(model, n, clip=clips[0], time=rng.uniform(0, 10, n), speed=rng.uniform(0.8, 1.2, n),
                          weight=0.6)
        world.set_layer(ids, 1, clip=clips[1], time=rng.uniform(0, 10, n), speed=rng.uniform(0.8, 1.2, n),
                        weight=0.4)
        table = world.table(model)
        samples = {name: [] for name, _ in FRAME}
        for f in range(warmup + frames):
            for name, stage in FRAME:
                t0 = time.perf_counter()
                stage(table, dt)
                t1 = time.perf_counter()
                if f >= warmup:
                    samples[name].append(t1 - t0)
        stages = {name: float(np.median(v) * 1e3) for name, v in samples.items()}
        totals = np.sum([samples[name] for name, _ in FRAME], axis=0)
        total = float(np.median(totals) * 1e3)
        results.append({"n": n, "stages_ms": stages, "total_ms": total,
                        "per_character_us": total * 1e3 / max(n, 1),
                        "vertices_per_second": n * model.mesh.num_vertices / (stages["skin_meshes"] / 1e3)
                        if stages["skin_meshes"] > 0 else None})
    return {
        "benchmark": "pipeline",
        "model": model.name,
        "source": model.source,
        "joints": model.skeleton.num_joints,
        "vertices": model.mesh.num_vertices,
        "max_influences": model.mesh.max_influences,
        "clips": clips,
        "frames": frames,
        "warmup": warmup,
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "numba_threads": _numba_threads()},
        "results": results,
    }


def _numba_threads():
    import numba

    return {"threads": numba.get_num_threads(), "layer": numba.config.THREADING_LAYER}


def format_table(report: dict) -> str:
    stage_names = list(report["results"][0]["stages_ms"]) if report["results"] else []
    head = ["N"] + stage_names + ["total ms", "us/char"]
    rows = [head]
    for r in report["results"]:
        rows.append([str(r["n"])] + [f"{r['stages_ms'][s]:.3f}" for s in stage_names]
                    + [f"{r['total_ms']:.3f}", f"{r['per_character_us']:.2f}"])
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [f"{report['model']}: {report['joints']} joints, {report['vertices']} vertices, "
             f"clips {report['clips'][0]} + {report['clips'][1]}; median ms per frame over {report['frames']} frames"]
    for k, row in enumerate(rows):
        lines.append("  ".join(cell.rjust(w) for cell, w in zip(row, widths)))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run_from_args(args) -> int:
    from .formats import load

    path = args.model or default_model_path()
    if path is None:
        raise ApiError("bench: no --model given and ../shared/assets/gltf/khronos/Fox.glb not found "
                       "(set OSLECS_ASSETS or pass --model)")
    if any(n < 0 for n in args.sizes) or args.frames < 1 or args.warmup < 0:
        raise ApiError("bench: sizes must be >= 0, --frames >= 1, --warmup >= 0")
    model = load(path)
    report = bench_pipeline(model, args.sizes, clips=args.clips, frames=args.frames, warmup=args.warmup,
                            seed=args.seed)
    print(format_table(report))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    print(f"wrote {out}")
    return 0

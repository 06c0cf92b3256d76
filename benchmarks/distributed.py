"""Distributed rendering measured (``python -m benchmarks.distributed [SCENE] [--frames N]``): one
scene rendered by one process (``oslecs run``), and by a LocalCluster of 1 and of 2 workers, to
PNG folders; throughput against the one process, and the overheads a farm pays (worker start:
models and kernels loaded once per worker; per chunk: scheduling, build and re-simulation to its
first frame), so that time ~ frames x render time / workers + those overheads.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from .machine import machine

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "random_crowd.toml"


def bench_distributed(scene_path=SCENE, frames: int = 60, resolution=(640, 360), chunk_frames: int = 10) -> dict:
    from oslecs.distributed import run_distributed
    from oslecs.runner import run_scene
    from oslecs.scene import read_scene

    rows = []
    with tempfile.TemporaryDirectory(prefix="oslecs-bench-dist-") as tmp:
        t0 = time.perf_counter()
        summary = run_scene(read_scene(scene_path), out=Path(tmp) / "one", frames=(0, frames),
                            resolution=resolution, quiet=True)
        one = time.perf_counter() - t0
        rows.append({"how": "1 process", "seconds": one, "frames_per_second": frames / one,
                     "render_ms": summary["rendering"], "animation_ms": summary["animation"]})
        for workers in (1, 2):
            report = run_distributed(read_scene(scene_path), out=Path(tmp) / f"w{workers}", frames=(0, frames),
                                     resolution=resolution, workers=workers, chunk_frames=chunk_frames, quiet=True)
            chunks = report["chunks"]
            rows.append({"how": f"{workers} worker{'s' if workers > 1 else ''}", "seconds": report["seconds"],
                         "frames_per_second": report["frames_per_second"], "worker_start_s": report["worker_warm_s"],
                         "chunks": len(chunks),
                         "chunk_s": sum(c["seconds"] for c in chunks) / len(chunks),
                         "resimulation_s": sum(c["resimulation_s"] for c in chunks) / len(chunks),
                         "build_s": sum(c["build_s"] for c in chunks) / len(chunks),
                         "per_worker": report["workers"]})
    # the alternative to re-simulating: shipping each chunk the world's state (every table's and the
    # agents' columns), as large as this at the scene's size
    from oslecs.runner import build

    run = build(read_scene(scene_path))
    run.world.step(1 / 30)
    state = sum(run.world.table(m).nbytes for m in run.world.models)
    state += run.world._agents.nbytes if getattr(run.world, "_agents", None) is not None else 0
    base = rows[0]["frames_per_second"]
    for r in rows:
        r["speed_up"] = r["frames_per_second"] / base
    return {"benchmark": "distributed", "machine": machine(), "scene": str(scene_path), "frames": frames,
            "resolution": list(resolution), "chunk_frames": chunk_frames, "state_bytes": state, "rows": rows}


def format_distributed(report: dict) -> str:
    lines = [f"{Path(report['scene']).name}, {report['frames']} frames at {report['resolution'][0]}x"
             f"{report['resolution'][1]}, chunks of {report['chunk_frames']}", "",
             "| run | wall s | frames/s | vs 1 process | worker start s | chunks | s a chunk | build s a chunk "
             "| re-simulation s a chunk |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    if "state_bytes" in report:
        mib = report["state_bytes"] / 2**20
        lines[0] += f"; the world's state (what a chunk would be shipped instead): {mib:.1f} MiB"
    for r in report["rows"]:
        extra = (f"{r['worker_start_s']:.1f} | {r['chunks']} | {r['chunk_s']:.2f} | {r['build_s']:.2f} | "
                 f"{r['resimulation_s']:.2f}" if "chunks" in r else " | | | | ")
        lines.append(f"| {r['how']} | {r['seconds']:.1f} | {r['frames_per_second']:.2f} | {r['speed_up']:.2f}x | "
                     f"{extra} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene", nargs="?", default=str(SCENE))
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--chunk-frames", type=int, default=10)
    p.add_argument("--out", default="benchmarks/results/distributed.json")
    args = p.parse_args(argv)
    report = bench_distributed(args.scene, args.frames, chunk_frames=args.chunk_frames)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1))
    print(format_distributed(report))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

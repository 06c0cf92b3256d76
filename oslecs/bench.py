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
PROPAGATION_JOINTS = (19, 31, 100)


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
    p.add_argument("--out", default=None,
                   help="JSON output (default: benchmarks/results/pipeline.json, "
                        "or propagation.json with --propagation)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--propagation", action="store_true",
                   help="instead: post-effect partial propagation against full forward kinematics, on synthetic "
                        "humanoid skeletons (no model file needed)")
    p.add_argument("--characters", type=int, default=1000,
                   help="characters, each with one post-effect, for --propagation (default: %(default)s)")
    p.add_argument("--joints", nargs="+", type=int, default=list(PROPAGATION_JOINTS), metavar="J",
                   help="skeleton sizes for --propagation (default: %(default)s)")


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


def _machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "numba_threads": _numba_threads()}


_CORE = (  # name, parent, offset (metres, +Y up, +Z forward): 19 joints
    ("Hips", None, (0, 1.0, 0)), ("Spine", "Hips", (0, 0.12, 0)), ("Chest", "Spine", (0, 0.25, 0)),
    ("Neck", "Chest", (0, 0.22, 0)), ("Head", "Neck", (0, 0.1, 0)),
    ("LeftShoulder", "Chest", (0.05, 0.18, 0)), ("LeftArm", "LeftShoulder", (0.12, 0, 0)),
    ("LeftForeArm", "LeftArm", (0.28, 0, 0)), ("LeftHand", "LeftForeArm", (0.25, 0, 0)),
    ("RightShoulder", "Chest", (-0.05, 0.18, 0)), ("RightArm", "RightShoulder", (-0.12, 0, 0)),
    ("RightForeArm", "RightArm", (-0.28, 0, 0)), ("RightHand", "RightForeArm", (-0.25, 0, 0)),
    ("LeftUpLeg", "Hips", (0.1, -0.05, 0)), ("LeftLeg", "LeftUpLeg", (0, -0.45, 0)),
    ("LeftFoot", "LeftLeg", (0, -0.42, 0)), ("RightUpLeg", "Hips", (-0.1, -0.05, 0)),
    ("RightLeg", "RightUpLeg", (0, -0.45, 0)), ("RightFoot", "RightLeg", (0, -0.42, 0)),
)


def humanoid_skeleton(joints: int):
    """A humanoid-shaped skeleton of ``joints >= 19`` joints: the 19-joint body, then three-segment
    fingers on alternate hands (up to ten), then single face joints on the head."""
    from .model import Skeleton

    if joints < len(_CORE):
        raise ApiError(f"bench: a humanoid skeleton needs at least {len(_CORE)} joints, got {joints}")
    names = [c[0] for c in _CORE]
    parents = [-1 if c[1] is None else names.index(c[1]) for c in _CORE]
    offsets = [c[2] for c in _CORE]
    finger = 0
    while len(names) < joints and finger < 10:
        side = "Left" if finger % 2 == 0 else "Right"
        sign = 1 if side == "Left" else -1
        parent = names.index(f"{side}Hand")
        for seg in range(3):
            if len(names) == joints:
                break
            names.append(f"{side}Finger{finger // 2}_{seg}")
            parents.append(parent)
            offsets.append((sign * (0.08 if seg == 0 else 0.03), 0, 0.02 * (finger // 2 - 2) if seg == 0 else 0))
            parent = len(names) - 1
        finger += 1
    head = names.index("Head")
    while len(names) < joints:
        k = len(names)
        names.append(f"Face{k}")
        parents.append(head)
        offsets.append((0.01 * (k % 7 - 3), 0.05 + 0.01 * (k % 5), 0.08))
    j = len(names)
    return Skeleton(names, parents, offsets, np.tile([0.0, 0, 0, 1], (j, 1)), np.ones((j, 3)))


def _swaying_clip(num_joints: int, rng):
    from .model import ROTATION, Clip
    from .transforms import quat_from_axis_angle

    tracks = {}
    times = np.linspace(0.0, 1.0, 5)
    for j in range(num_joints):
        axis = rng.normal(size=3)
        q = quat_from_axis_angle(axis / np.linalg.norm(axis), 0.3 * np.sin(2 * np.pi * times + rng.uniform(0, 6)))
        tracks[(j, ROTATION)] = (times, q, "LINEAR")
    return Clip.from_tracks("sway", num_joints, tracks)


def bench_propagation(joint_counts=PROPAGATION_JOINTS, *, characters=1000, frames=60, warmup=5, seed=0) -> dict:
    """Post-effect stage with partial propagation against the same effect followed by full FK.

    For each skeleton size, with one ``look_at`` post-effect per character on a joint high in the
    hierarchy (``Spine``: most joints below it) and on one low (``LeftLeg``: only the foot below),
    times ``apply_post_effects`` (effect + re-propagation to the joint's descendants) and the
    same kernel re-running forward kinematics over every other non-root joint (what the effect would cost
    without partial propagation), interleaved frame by frame after ``warmup`` frames. The pose is
    re-animated (untimed) before each measured call. Returns a JSON-ready dict of medians in ms.
    """
    from dataclasses import replace

    from systems.effects import apply_post_effects
    from systems.local_to_model import local_to_model
    from systems.schedule import FRAME

    from .model import Model
    from .procedural import bone_mesh
    from .random import Uniform
    from .world import World

    rng = np.random.default_rng(seed)
    before_post = [stage for name, stage in FRAME if name not in ("apply_post_effects", "skin_meshes")]
    rows = []
    for nj in joint_counts:
        sk = humanoid_skeleton(nj)
        model = Model(f"humanoid{nj}", sk, bone_mesh(sk), {"sway": _swaying_clip(nj, rng)})
        for where, joint in (("high", "Spine"), ("low", "LeftLeg")):
            world = World(layers=1)
            ids = world.spawn(model, characters, clip="sway", time=rng.uniform(0, 1, characters),
                              speed=rng.uniform(0.8, 1.2, characters))
            table = world.table(model)
            partial = world.add_effect(ids, "look_at", [joint], seed=seed, limit=45.0,
                                       target=(Uniform(-3, 3), 1.6, Uniform(2, 6)))
            j = int(partial.joints[0])
            # every joint but the effect's own and the root (placement @ local: not this kernel's job)
            others = np.array([d for d in range(nj) if d != j and sk.parents[d] >= 0], np.int32)
            full = replace(partial, descendant_start=np.array([0, len(others)], np.int32), descendants=others)
            samples = {"partial": [], "full": [], "local_to_model": []}
            diff = 0.0
            for f in range(warmup + frames):
                for stage in before_post:
                    stage(table, 1 / 30)
                t0 = time.perf_counter()
                local_to_model(table)
                t1 = time.perf_counter()
                table.effects = [partial]
                apply_post_effects(table)
                t2 = time.perf_counter()
                got = table.columns["model_matrices"][: table.count].copy() if f == warmup + frames - 1 else None
                local_to_model(table)
                table.effects = [full]
                t3 = time.perf_counter()
                apply_post_effects(table)
                t4 = time.perf_counter()
                if got is not None:
                    diff = float(np.abs(got - table.columns["model_matrices"][: table.count]).max())
                if f >= warmup:
                    samples["local_to_model"].append(t1 - t0)
                    samples["partial"].append(t2 - t1)
                    samples["full"].append(t4 - t3)
            med = {k: float(np.median(v) * 1e3) for k, v in samples.items()}
            rows.append({"joints": nj, "effect_joint": joint, "position": where,
                         "descendants": int(partial.descendant_start[-1]), "recomputed_full": len(others),
                         "partial_ms": med["partial"], "full_ms": med["full"],
                         "local_to_model_ms": med["local_to_model"],
                         "speedup": med["full"] / med["partial"] if med["partial"] > 0 else None,
                         "max_abs_difference": diff})
    return {"benchmark": "propagation", "characters": characters, "effect": "look_at", "frames": frames,
            "warmup": warmup, "machine": _machine(), "propagation": rows}


def format_propagation(report: dict) -> str:
    head = ["joints", "effect at", "desc.", "partial ms", "full FK ms", "speedup", "local_to_model ms"]
    rows = [head] + [[str(r["joints"]), f"{r['effect_joint']} ({r['position']})", str(r["descendants"]),
                      f"{r['partial_ms']:.3f}", f"{r['full_ms']:.3f}",
                      f"{r['speedup']:.1f}x" if r["speedup"] else "-", f"{r['local_to_model_ms']:.3f}"]
                     for r in report["propagation"]]
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [f"post-effect propagation: {report['characters']} characters, one {report['effect']} each; "
             f"median ms per frame over {report['frames']} frames",
             "(partial: the effect's descendants only; full: every other non-root joint)"]
    for k, row in enumerate(rows):
        lines.append("  ".join(cell.rjust(w) for cell, w in zip(row, widths)))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _write(report: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    print(f"wrote {out}")


def run_from_args(args) -> int:
    from .formats import load

    if getattr(args, "propagation", False):
        if args.characters < 1 or args.frames < 1 or args.warmup < 0:
            raise ApiError("bench: --characters and --frames must be >= 1, --warmup >= 0")
        report = bench_propagation(args.joints, characters=args.characters, frames=args.frames,
                                   warmup=args.warmup, seed=args.seed)
        print(format_propagation(report))
        _write(report, Path(args.out or "benchmarks/results/propagation.json"))
        return 0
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
    _write(report, Path(args.out or "benchmarks/results/pipeline.json"))
    return 0

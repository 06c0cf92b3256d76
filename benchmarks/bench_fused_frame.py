"""Measurement prototype: the frame as one parallel region against the frame as stages.

``python -m benchmarks.bench_fused_frame [--workloads cesium fox] [--sizes 100 1000 10000]`` (from the checkout)

Not part of the library. It asks what a crowd of 100 would gain if the frame were not a sequence of
stages (systems/, each a parallel region of its own, with its Python side and numba's dispatch) but
one parallel region in which each thread takes half of a table's rows through clocks, sampling,
blending, forward kinematics and skinning. Each half runs the stages' own kernels, compiled without
``parallel`` and called on the half's rows (the skinning kernel with one chunk and its own scratch),
so the rows stay on one core from the clocks to the mesh and a frame pays one launch, one dispatch
and one Python call. Only tables without effects, pose sharing or update rates (the CesiumMan and Fox
workloads).

Before timing it checks that a few frames of it give bit for bit the stages' vertices, normals,
joint matrices and sample times, and stops if not. Then ``oslecs bench``'s own measurement times
the frames of both, every size interleaved (untimed frames for at least 5 ms, then one timed frame),
and it prints and writes (``--out``, JSON) the median cost per character and its spread from the
smallest size to the largest.

A caveat measured with it: a stage kernel compiled without ``parallel`` runs its rows slower than
the parallel kernel does on one thread (numba lowers the two loops differently), so the prototype's
per-character cost is an upper bound at every size, and what it shows is the spread.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from numba import njit, prange

from benchmarks.harness import _measure, world_frame
from benchmarks.workloads import build_world, workloads
from oslecs.errors import ApiError
from systems import blending, clock, local_to_model, sampling, skinning
from systems._quat import JIT
from systems.columns import live
from systems.schedule import Stage

_SERIAL = {k: v for k, v in JIT.items() if k != "cache"}  # not cached: numba would hand back the parallel entry
_sample = njit(**_SERIAL)(sampling._sample.py_func)
_blend = njit(**_SERIAL)(blending._blend.py_func)
_fk = njit(**_SERIAL)(local_to_model._fk.py_func)
_skin = njit(**_SERIAL)(skinning._skin.py_func)
_CORE = ("advance_clocks", "sample_clips", "blend_layers", "local_to_model", "skin_meshes")


@njit(parallel=True, **_SERIAL)
def _frame_kernel(bounds, rows0, rows1, singles, dt, clip, layer_time, speed, mode, sync, weight, fade_rate,
                  target, fade_out, durations, sample_time, key_start, key_count, value_start, interp, times, values,
                  rest_t, rest_r, rest_s, layer_t, layer_r, layer_s, layer_blend, layer_mask, layer_reference, masks,
                  ref_t, ref_r, ref_s, threshold, local_t, local_r, local_s, parents, placement, posed, model,
                  palette_joints, inverse_bind, bind_positions, bind_normals, skin_count, skin_visit, skin_joints,
                  skin_weights, scratch, vertices, normals, stream):
    for c in prange(2):
        r0, r1 = bounds[c], bounds[c + 1]
        rows = rows0 if c == 0 else rows1
        clock._advance_serial(clip[r0:r1], layer_time[r0:r1], speed[r0:r1], mode[r0:r1], sync[r0:r1],
                              weight[r0:r1], fade_rate[r0:r1], target[r0:r1], fade_out[r0:r1], durations, dt,
                              sample_time[r0:r1])
        _sample(rows, clip, sample_time, key_start, key_count, value_start, interp, times, values, rest_t, rest_r,
                rest_s, layer_t, layer_r, layer_s)
        _blend(rows, clip, weight, layer_blend, layer_mask, layer_reference, layer_t, layer_r, layer_s, masks, ref_t,
               ref_r, ref_s, rest_t, rest_r, rest_s, threshold, local_t, local_r, local_s)
        _fk(rows, parents, local_t, local_r, local_s, placement, posed, model)
        _skin(model, rows, singles[c], 1, palette_joints, inverse_bind, bind_positions, bind_normals, skin_count,
              skin_visit, skin_joints, skin_weights, scratch[c: c + 1], vertices, normals, stream, 3 * bind_positions.shape[0], 0)


def _arguments(table) -> tuple:
    """The frame kernel's arguments after ``dt`` for ``table`` (rows split in halves), made once."""
    n, h, rt = table.count, table.count // 2, table.runtime
    clocks = live(table, "advance_clocks", "layer_clip", "layer_time", "layer_speed", "layer_mode", "layer_sync",
                  "layer_weight", "layer_fade_rate", "layer_weight_target", "layer_fade_out", "layer_sample_time")
    layers = live(table, "sample_clips", "layer_translation", "layer_rotation", "layer_scale")
    blend = live(table, "blend_layers", "layer_blend", "layer_mask", "layer_reference")
    pose = live(table, "local_to_model", "local_translation", "local_rotation", "local_scale", "placement",
                "placement_posed", "world_matrices")
    out = live(table, "skin_meshes", "vertices", "normals")
    stream = skinning.STREAM_ABOVE >= 0 and out[0].nbytes + out[1].nbytes > skinning.STREAM_ABOVE
    head = (np.array([0, h, n], np.int64), np.arange(0, h, dtype=np.int64), np.arange(h, n, dtype=np.int64),
            np.array([skinning.single_count(h), skinning.single_count(n - h)], np.int64))
    return head, (*clocks[:-1], rt.durations, clocks[-1], rt.track_key_start, rt.track_key_count,
                  rt.track_value_start, rt.track_interp, rt.times, rt.values, rt.rest_translation,
                  rt.rest_rotation, rt.rest_scale, *layers, *blend, rt.masks, rt.reference_translation,
                  rt.reference_rotation, rt.reference_scale, blending.REST_THRESHOLD, *pose[:3], rt.parents,
                  *pose[3:], rt.palette_joints, rt.palette_inverse_bind, rt.bind_positions, rt.bind_normals,
                  rt.skin_count, rt.skin_visit, rt.skin_joints, rt.skin_weights, rt.skin_scratch(), *out, stream)


def fused_stages(plans: dict) -> tuple:
    """The fused frame as a world's stages: one stage that runs a table's
    frame as one parallel region (``plans``: the kernel's arguments, by table, made on first use)."""
    def fused(table, dt):
        plan = plans.get(id(table))
        if plan is None:
            plan = plans[id(table)] = _arguments(table)
        head, rest = plan
        _frame_kernel(*head, dt, *rest)

    return (Stage("fused", fused, "fused"),)


def check(workload, n: int = 37, frames: int = 3) -> dict:
    """Max |stages - fused| of the compared columns after ``frames`` frames of ``n`` characters."""
    staged, (world, tables) = build_world(workload, n), build_world(workload, n)
    world.stages = fused_stages({})
    for _ in range(frames):
        staged[0].step(1 / 30)
        world.step(1 / 30)
    return {col: max(float(np.abs(a.columns[col][: a.count] - b.columns[col][: b.count]).max())
                     for a, b in zip(staged[1], tables) if a.count)
            for col in ("vertices", "normals", "world_matrices", "layer_sample_time")}


def measure(workload, sizes, rounds: int, dt: float = 1 / 30) -> dict:
    """Median us per character and spread of the stages, of the five of them the fused frame runs
    (the sum of their medians) and of the fused frame, timed by the harness (``benchmarks.harness._measure``:
    every size's frames interleaved, each timed one after at least 5 ms of untimed ones)."""
    builds = []
    for n in sizes:
        builds.append((f"{n}:stages", *world_frame(build_world(workload, n)[0])))
        fused, _ = build_world(workload, n)
        fused.stages = fused_stages({})
        builds.append((f"{n}:fused", *world_frame(fused)))
    timed = _measure(builds, rounds, 1, dt)
    totals = {"stages": {}, "stages_core": {}, "fused": {}}
    for n in sizes:
        totals["stages"][n] = timed[f"{n}:stages"]["total_ms"]
        totals["stages_core"][n] = sum(timed[f"{n}:stages"]["stages_ms"][k] for k in _CORE)
        totals["fused"][n] = timed[f"{n}:fused"]["total_ms"]
    out = {}
    for label, by_size in totals.items():
        per = {n: ms * 1e3 / n for n, ms in by_size.items()}
        out[label] = {"per_character_us": per, "spread": max(per.values()) / min(per.values())}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workloads", nargs="+", default=["cesium", "fox"], choices=["cesium", "fox"])
    p.add_argument("--sizes", nargs="+", type=int, default=[100, 1000, 10000], metavar="N")
    p.add_argument("--rounds", type=int, default=40, help="timed frames per size and build (default: %(default)s)")
    p.add_argument("--out", type=Path, default=None, help="JSON results (default: none)")
    args = p.parse_args(argv)
    if any(n < 2 for n in args.sizes) or args.rounds < 1:
        p.error("sizes must be >= 2 (two halves) and --rounds >= 1")
    report = {"command": " ".join(sys.argv), "workloads": {}}
    try:
        chosen = workloads(args.workloads)
    except ApiError as e:
        print(e, file=sys.stderr)
        return 2
    for workload in chosen:
        if any(g.effects for g in workload.groups):
            p.error(f"{workload.name}: the prototype runs no effects")
        diff = check(workload)
        if any(v != 0 for v in diff.values()):
            print(f"{workload.name}: the fused frame differs from the stages: {diff}", file=sys.stderr)
            return 1
        result = measure(workload, args.sizes, args.rounds)
        report["workloads"][workload.name] = result
        for label, r in result.items():
            cells = "  ".join(f"{n}: {us:.2f}" for n, us in r["per_character_us"].items())
            print(f"{workload.name:7s} {label:12s} us/char  {cells}   spread {r['spread']:.3f}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(json.dumps(report, indent=1))
        tmp.replace(args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

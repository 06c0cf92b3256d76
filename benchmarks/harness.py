"""The benchmark harness: median time per stage per frame, at several crowd sizes, per workload.

``oslecs bench`` runs the workloads of :mod:`benchmarks.workloads` (CesiumMan one clip, a
synthetic ozz-animation-shaped crowd, Fox two clips, a mixed crowd). For each workload, every
size's worlds are built first and their frames interleaved, a timed frame of each in turn (after
untimed ones, see ``_measure``), so that all sizes are measured on the same (noisy) machine: the
current stages, the previous skinning stage (:mod:`benchmarks.reference`, up to
``--before-max`` characters), for a mixed workload the same counts one model per world, the same
crowd at reduced update rates (a quarter of the characters posed every frame, a quarter every
2nd, half every 4th: half the posing work; standing, and walking so that every held character is
moved every frame; up to ``--reduced-max`` characters, :mod:`systems.update_rate`), the same
crowd sharing poses (every character, at a step of one frame; up to ``--shared-max`` characters,
:mod:`systems.pose_sharing`), and write-only fills of each size's skinned output, with ordinary
and with non-temporal stores (the bandwidth the skinning stage is compared with). A
STREAM-style copy/fill runs at the start and the end; the naive numpy pipeline runs up to
``--naive-max`` characters. A ratio between two builds of a size (reduced rates or pose sharing
against full rate, the mixed crowd against one model per world) is the median over rounds of the
ratio of their timed frames in that round. Writes JSON, Markdown tables and a scaling plot
(matplotlib, imported only then).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from oslecs.errors import ApiError
from oslecs.formats import load
from systems.columns import column_specs
from systems.pose_sharing import shared_count
from systems.schedule import FRAME

from .machine import _cpu_times, _fill, _fill_streaming, _load, machine, steal_fraction, stream
from .agents import AGENT_SIZES, bench_agents, format_agents
from .feet import FEET_SIZES, bench_feet, format_feet
from .skinning import SKINNING_SIZES, bench_skinning, format_skinning
from .render import RENDER_SIZES, bench_render, format_render
from .propagation import PROPAGATION_JOINTS, bench_propagation, format_propagation
from .reference import NaivePipeline, skin_before
from .report import _target, markdown
from .workloads import Workload, build_world, split, workloads

DEFAULT_SIZES = (1, 10, 100, 1000, 4000, 10000)
QUICK_SIZES = (1, 10)
OUTPUT_COLUMNS = ("vertices", "normals")


def add_arguments(p) -> None:
    p.add_argument("--workloads", nargs="+", metavar="NAME",
                   help="cesium, ozz, fox, mixed, model (default: all that can run here; with --model: model)")
    p.add_argument("--model", help="a model file for the 'model' workload")
    p.add_argument("--clips", nargs="+", metavar="CLIP",
                   help="one or two clips of --model (default: its first two)")
    p.add_argument("--sizes", nargs="+", type=int, default=None, metavar="N",
                   help=f"crowd sizes (default: {' '.join(map(str, DEFAULT_SIZES))})")
    p.add_argument("--frames", type=int, default=None, help="measured frames per size (default: 20)")
    p.add_argument("--warmup", type=int, default=None, help="unmeasured frames first (default: 3)")
    p.add_argument("--before-max", type=int, default=1000, metavar="N",
                   help="run the previous skinning kernel up to this crowd size (default: %(default)s)")
    p.add_argument("--naive-max", type=int, default=100, metavar="N",
                   help="run the naive numpy pipeline up to this crowd size (default: %(default)s)")
    p.add_argument("--reduced-max", type=int, default=10000, metavar="N",
                   help="also run the crowd at reduced update rates up to this crowd size (default: %(default)s)")
    p.add_argument("--shared-max", type=int, default=10000, metavar="N",
                   help="also run the crowd sharing poses up to this crowd size (default: %(default)s)")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run: sizes 1 10, 2 frames, the ozz workload (or --model), small bandwidth test")
    p.add_argument("--out", default=None,
                   help="JSON output (default: benchmarks/results/pipeline.json, "
                        "or propagation.json with --propagation)")
    p.add_argument("--plot", default="benchmarks/scaling.png", help="scaling plot, PNG (default: %(default)s)")
    p.add_argument("--no-plot", action="store_true", help="write no plot")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--propagation", action="store_true",
                   help="instead: post-effect partial propagation against full forward kinematics, on synthetic "
                        "humanoid skeletons (no model file needed)")
    p.add_argument("--agents", action="store_true",
                   help="instead: agents' avoidance (grid + ORCA) on a crossing at 2 agents/m^2, against RVO2 "
                        "through pyrvo when it is installed; --sizes are agent counts (default: "
                        f"{' '.join(map(str, AGENT_SIZES))})")
    p.add_argument("--no-rvo2", action="store_true", help="with --agents: do not run RVO2")
    p.add_argument("--render", action="store_true",
                   help="instead: rendering a crowd (CesiumMan from the shared assets, else the humanoid): each "
                        "phase of a frame, level of detail off and on, at 640x360 and 1280x720; --sizes are "
                        f"character counts (default: {' '.join(map(str, RENDER_SIZES))})")
    p.add_argument("--feet", action="store_true",
                   help="instead: planted feet: foot sliding over whole walks (straight, turning, over hills) "
                        "with and without World.plant_feet, and the plant_feet stage's cost; --sizes are character "
                        f"counts (default: {' '.join(map(str, FEET_SIZES))})")
    p.add_argument("--skinning", action="store_true",
                   help="instead: the skin stage's methods (linear blend, dual quaternions) on the same crowds; "
                        f"--sizes are character counts (default: {' '.join(map(str, SKINNING_SIZES))})")
    p.add_argument("--characters", type=int, default=1000,
                   help="characters, each with one post-effect, for --propagation (default: %(default)s)")
    p.add_argument("--joints", nargs="+", type=int, default=list(PROPAGATION_JOINTS), metavar="J",
                   help="skeleton sizes for --propagation (default: %(default)s)")


# -- the pipeline -------------------------------------------------------------------------------

def world_frame(world, before=None):
    """A build's frame, ``frame(dt, timings)``: ``world.step`` timed by stage (``before(world, dt)``
    first, untimed: the harness's own work); and the names of its stages."""
    def frame(dt, timings):
        if before is not None:
            before(world, dt)
        world.step(dt, timings=timings)

    return frame, [s.name for s in world.stages]


def timed_call(name, run):
    """A build of one timed call ``run()`` (a fill of the output's bytes), as :func:`world_frame`."""
    def frame(dt, timings):
        start = time.perf_counter()
        run()
        timings[name] = timings.get(name, 0.0) + (time.perf_counter() - start)

    return frame, [name]


#: Update rates of the reduced-rate builds, by quarter of each table's rows: half the posing work.
REDUCED_RATES = (1, 2, 4, 4)


def _reduce_rates(world, tables) -> None:
    for t in tables:
        n = t.count
        if n:
            quarter = np.arange(n) * len(REDUCED_RATES) // n
            world.set_update_rate(t.entity[:n], np.asarray(REDUCED_RATES)[quarter])


def _share_poses(world, tables, step) -> None:
    for t in tables:
        if t.count:
            world.set_pose_sharing(t.entity[: t.count], step)


def _walk(world, dt):
    """Move every character (the harness's walking crowd): 1 m/s along x."""
    for model in world.models:
        table = world.table(model)
        table.columns["placement"][: table.count, 0, 3] += np.float32(dt)


def _memory(tables) -> dict:
    """Bytes per character (runtime state and skinned output separately) and shared bytes per model."""
    state = output = 0
    before = 0
    shared = 0
    chars = sum(t.count for t in tables)
    for t in tables:
        rt = t.runtime
        specs = column_specs(t.layers, rt.num_joints, rt.num_vertices)
        row = {name: int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
               for name, (shape, dtype, _) in specs.items()}
        out_row = sum(row[k] for k in OUTPUT_COLUMNS)
        state += t.count * (sum(row.values()) - out_row)
        output += t.count * out_row
        before += t.count * rt.num_palette * 48  # the skin_matrices column the previous kernel needed
        shared += sum(v.nbytes for v in vars(rt).values() if isinstance(v, np.ndarray)) + rt.skin_scratch().nbytes
    per = max(chars, 1)
    return {"state_bytes_per_character": state / per, "output_bytes_per_character": output / per,
            "removed_skin_matrices_bytes_per_character": before / per, "shared_bytes_per_model": shared / len(tables)}


def paired_ratio(frames_a, frames_b):
    """The median over frames of ``a / b``, frame by frame (the two builds' timed frames of one
    round are close in time, so a slow change of the machine's speed cancels in each ratio); None
    without frames or with a zero frame in ``b``."""
    a, b = np.asarray(frames_a, float), np.asarray(frames_b, float)
    if a.size == 0 or a.shape != b.shape or np.any(b <= 0):
        return None
    return float(np.median(a / b))


#: Each build's timed frame follows untimed frames of it: at least one, and at least this many
#: milliseconds of them (see _measure).
SETTLE_MS = 5.0


def _measure(builds, frames, warmup, dt, settle_ms=SETTLE_MS) -> dict:
    """Interleave frames of every ``(label, frame, stage names)`` in ``builds`` (:func:`world_frame`,
    :func:`timed_call`); medians in ms.

    Each build's turn is untimed frames (at least one, and at least ``settle_ms`` of them) and one
    timed frame: the timed frame sees its own data in the caches and the threads awake, as in a
    loop of frames of one crowd (the steady state the figures describe), while the turns of all
    builds alternate in time. One settling frame was not enough for a small crowd after the large
    ones and the output fills; 5 ms is 6 frames of 100 CesiumMan, and one of 1,000 (figures:
    RESULTS.md, "Why the constants")."""
    totals = {label: [] for label, *_ in builds}
    per_stage = {label: {name: [] for name in names} for label, _, names in builds}
    for f in range(warmup + frames):
        for label, frame, names in builds:
            start = time.perf_counter()
            settled = 0
            while settled == 0 or (time.perf_counter() - start) * 1e3 < settle_ms:
                frame(dt, {})
                settled += 1
            samples = dict.fromkeys(names, 0.0)
            frame(dt, samples)
            if f >= warmup:
                totals[label].append(sum(samples.values()))
                for name in names:
                    per_stage[label][name].append(samples[name])
    return {label: {"total_ms": float(np.median(totals[label]) * 1e3),
                    "stages_ms": {k: float(np.median(v) * 1e3) for k, v in per_stage[label].items()},
                    "frames_ms": [t * 1e3 for t in totals[label]]}
            for label in totals}


def bench_workload(workload, sizes, *, frames=20, warmup=3, dt=1 / 30, seed=0, before_max=1000,
                   naive_max=100, naive_frames=2, reduced_max=10000, shared_max=10000) -> dict:
    """Per-size medians of ``workload`` (see the module docstring); a JSON-ready dict."""
    # Every size's worlds are built first and their frames interleaved (settling frames and a
    # timed frame of each build in turn, see _measure), so the per-character costs of different
    # sizes see the same machine.
    sizes = list(dict.fromkeys(sizes))  # each size once: it labels its builds
    builds, worlds, shared_tables = [], {}, {}
    need = 0
    for n in sizes:
        world, tables = build_world(workload, n, seed)
        worlds[n] = tables
        builds.append((f"{n}:after", *world_frame(world)))
        if n <= before_max:
            w2, t2 = build_world(workload, n, seed)
            bufs = {id(t): np.zeros((max(t.count, 1), t.runtime.num_palette, 3, 4), np.float32) for t in t2}
            w2.stages = tuple(s if s.name != "skin_meshes" else dataclasses.replace(
                s, run=lambda table, dt=0.0, bufs=bufs: skin_before(table, bufs[id(table)])) for s in FRAME)
            builds.append((f"{n}:before", *world_frame(w2)))
        if 1 <= n <= reduced_max:
            for label, before in (("reduced", None), ("reduced_walking", _walk)):
                w4, t4 = build_world(workload, n, seed)
                _reduce_rates(w4, t4)
                builds.append((f"{n}:{label}", *world_frame(w4, before)))
        if 1 <= n <= shared_max:
            w5, t5 = build_world(workload, n, seed)
            _share_poses(w5, t5, dt)
            shared_tables[n] = t5
            builds.append((f"{n}:shared", *world_frame(w5)))
        if len(workload.groups) > 1:  # the same counts of each model, one model per world
            for g, count in zip(workload.groups, split(n, workload.groups)):
                w3, _ = build_world(Workload(g.model.name, "", [g]), count, seed)
                builds.append((f"{n}:alone:{g.model.name}", *world_frame(w3)))
        need = max(need, 6 * sum(t.count * t.runtime.num_vertices for t in tables))
    fill = np.zeros(need, np.float32)  # write-only fills of each size's output bytes, in one buffer
    for n in sizes:
        a = fill[: 6 * sum(t.count * t.runtime.num_vertices for t in worlds[n])]
        builds.append((f"{n}:fill", *timed_call("fill", lambda a=a: _fill(a, 1.0))))
        builds.append((f"{n}:fill_nt", *timed_call("fill", lambda a=a: _fill_streaming(a, np.float32(1.0)))))
    timed_all = _measure(builds, frames, warmup, dt)
    del builds
    results = []
    for n in sizes:
        tables = worlds[n]
        timed = {k.split(":", 1)[1]: v for k, v in timed_all.items() if k.split(":", 1)[0] == str(n)}
        verts = sum(t.count * t.runtime.num_vertices for t in tables)
        after = timed["after"]
        skin_s = after["stages_ms"]["skin_meshes"] / 1e3
        total_s = after["total_ms"] / 1e3
        row = {"n": n, "stages_ms": after["stages_ms"], "total_ms": after["total_ms"],
               "per_character_us": after["total_ms"] * 1e3 / max(n, 1), "frames_ms": after["frames_ms"],
               "characters_per_second": n / total_s if total_s > 0 else None,
               "skinned_vertices": verts,
               "vertices_per_second": verts / skin_s if skin_s > 0 else None,
               "fill_ms": timed["fill"]["total_ms"],
               "streaming_fill_ms": timed["fill_nt"]["total_ms"],
               "skin_fraction_of_streaming_fill_bandwidth": timed["fill_nt"]["total_ms"] / after["stages_ms"]["skin_meshes"]
               if skin_s > 0 else None,
               "skin_fraction_of_fill_bandwidth": timed["fill"]["total_ms"] / after["stages_ms"]["skin_meshes"]
               if skin_s > 0 else None,
               "memory": _memory(tables)}
        if "before" in timed:
            b = timed["before"]
            row["before"] = {"stages_ms": b["stages_ms"], "total_ms": b["total_ms"],
                             "per_character_us": b["total_ms"] * 1e3 / max(n, 1),
                             "vertices_per_second": verts / (b["stages_ms"]["skin_meshes"] / 1e3)
                             if b["stages_ms"]["skin_meshes"] > 0 else None}
            row["speedup"] = b["total_ms"] / after["total_ms"] if after["total_ms"] > 0 else None
            row["skin_speedup"] = (b["stages_ms"]["skin_meshes"] / after["stages_ms"]["skin_meshes"]
                                   if skin_s > 0 else None)
        if "reduced" in timed:
            row["reduced_rate"] = {"rates": {"every": list(REDUCED_RATES), "of each table's rows": "quarters"},
                                   "posing_work_fraction": float(np.mean([1 / k for k in REDUCED_RATES]))}
            for label in ("reduced", "reduced_walking"):
                r = timed[label]
                row["reduced_rate"][label] = {"stages_ms": r["stages_ms"], "total_ms": r["total_ms"],
                                              "over_full_rate": paired_ratio(r["frames_ms"], after["frames_ms"])}
        if "shared" in timed:
            r = timed["shared"]
            counts = [shared_count(t) for t in shared_tables[n]]
            row["pose_sharing"] = {"step_s": dt, "characters": n, "poses": int(sum(c[1] for c in counts)),
                                   "stages_ms": r["stages_ms"], "total_ms": r["total_ms"],
                                   "over_full_rate": paired_ratio(r["frames_ms"], after["frames_ms"])}
        alone = {k.split(":", 1)[1]: v for k, v in timed.items() if k.startswith("alone:")}
        if alone:
            # per round of frames, the alone worlds' sum against the mixed world's frame of the round
            sums = np.sum([v["frames_ms"] for v in alone.values()], axis=0)
            row["alone_total_ms"] = {k: v["total_ms"] for k, v in alone.items()}
            row["alone_sum_ms"] = float(np.median(sums))
            row["mixed_over_alone"] = paired_ratio(after["frames_ms"], sums)
        if 1 <= n <= naive_max:
            row["naive"] = _naive(workload, n, seed, dt, naive_frames)
            row["naive"]["ratio"] = (row["naive"]["per_character_us"] / row["per_character_us"]
                                     if row["per_character_us"] > 0 else None)
        results.append(row)
    del worlds, shared_tables, fill
    return {"name": workload.name, "description": workload.description,
            "models": [{"name": g.model.name, "joints": g.model.skeleton.num_joints,
                        "palette": len(g.model.mesh.palette_joints), "vertices": g.model.mesh.num_vertices,
                        "max_influences": g.model.mesh.max_influences, "clips": list(g.clips), "share": g.share,
                        "effects": ["lean", "look_at"] if g.effects else []} for g in workload.groups],
            "results": results}


def _naive(workload, n, seed, dt, frames) -> dict:
    """Time the naive numpy pipeline on the workload's crowd of ``n``, after checking one frame
    against the kernels (largest vertex difference)."""
    world, tables = build_world(workload, n, seed)
    naive = [NaivePipeline(t) for t in tables if t.count]
    world.step(dt)
    for p in naive:
        p.step(dt, world.time)
    diff = max(float(np.abs(p.vertices - t.columns["vertices"][: t.count]).max())
               for p, t in zip(naive, [t for t in tables if t.count]))
    samples = []
    for _ in range(frames):
        world.time += dt
        t0 = time.perf_counter()
        for p in naive:
            p.step(dt, world.time)
        samples.append(time.perf_counter() - t0)
    ms = float(np.median(samples) * 1e3)
    return {"n": n, "frames": frames, "total_ms": ms, "per_character_us": ms * 1e3 / n,
            "max_vertex_difference": diff}


def bench(workloads, sizes, *, frames=20, warmup=3, dt=1 / 30, seed=0, before_max=1000, naive_max=100,
          naive_frames=2, stream_mb=256, reduced_max=10000, shared_max=10000) -> dict:
    """The whole report: machine, bandwidth (start and end), every workload at every size."""
    report = {"benchmark": "pipeline", "frames": frames, "warmup": warmup, "dt": dt,
              "load_average_start": _load(), "bandwidth_start": stream(stream_mb)}
    report["workloads"] = []
    for w in workloads:
        start = _cpu_times()
        result = bench_workload(w, sizes, frames=frames, warmup=warmup, dt=dt, seed=seed, before_max=before_max,
                                naive_max=naive_max, naive_frames=naive_frames, reduced_max=reduced_max,
                                shared_max=shared_max)
        result["cpu_steal_fraction"] = steal_fraction(start, _cpu_times())
        report["workloads"].append(result)
    report["bandwidth_end"] = stream(stream_mb)
    report["load_average_end"] = _load()
    report["machine"] = machine()  # after the kernels ran: numba knows its threading layer then
    report["targets"] = targets(report)
    return report


def bench_pipeline(model, sizes, *, clips=None, frames=20, warmup=3, dt=1 / 30, seed=0, **options) -> dict:
    """One model file's workload (``clips``: one or two; default its first two) at ``sizes``."""
    return bench(workloads(["model"], model=model, clips=clips, seed=seed), sizes, frames=frames, warmup=warmup,
                 dt=dt, seed=seed, **options)


def targets(report) -> list:
    """The issue's targets against this report: ``(target, value, met)`` rows (None: not measured)."""
    by = {w["name"]: {r["n"]: r for r in w["results"]} for w in report["workloads"]}
    rows = []

    def at(name, n, key):
        r = by.get(name, {}).get(n)
        return None if r is None else r.get(key)

    v = at("cesium", 1000, "total_ms")
    rows.append(("1,000 CesiumMan, whole frame <= 10 ms", v, None if v is None else v <= 10.0))
    v = at("ozz", 1000, "total_ms")
    rows.append(("1,000 ozz-like characters < 35 ms (ozz-animation, one core)", v, None if v is None else v < 35.0))
    for name in ("cesium", "ozz"):
        v = at(name, 1000, "vertices_per_second")
        rows.append((f"skinning >= 200 M vertices/s ({name}, 1,000)", None if v is None else v / 1e6,
                     None if v is None else v >= 200e6))
    for name, per in by.items():
        costs = [r["per_character_us"] for n, r in per.items() if 100 <= n <= 10000]
        if len(costs) >= 2:
            spread = max(costs) / min(costs)
            rows.append((f"per-character cost within 20% from 100 to 10,000 ({name})", spread, spread <= 1.2))
    for n, r in by.get("mixed", {}).items():
        if "mixed_over_alone" in r and n >= 100:
            v = r["mixed_over_alone"]
            rows.append((f"mixed crowd of {n} / same counts one model per world", v, v <= 1.05))
    return [{"target": t, "value": v, "met": m} for t, v, m in rows]


def format_table(report: dict) -> str:
    lines = []
    for w in report["workloads"]:
        stage_names = list(w["results"][0]["stages_ms"]) if w["results"] else []
        labels = {s.name: s.label for s in FRAME}
        short = [labels.get(s, s) for s in stage_names]
        head = ["N"] + short + ["total ms", "us/char", "Mvert/s", "before ms", "speedup", "naive x", "reduced ms (x)",
                                "walking ms (x)", "shared ms (x)"]
        rows = [head]
        for r in w["results"]:
            b = r.get("before")
            vps = r.get("vertices_per_second")
            rows.append([str(r["n"])] + [f"{r['stages_ms'][s]:.3f}" for s in stage_names]
                        + [f"{r['total_ms']:.3f}", f"{r['per_character_us']:.2f}",
                           f"{vps / 1e6:.0f}" if vps else "-", f"{b['total_ms']:.3f}" if b else "-",
                           f"{r['speedup']:.2f}" if b and r.get("speedup") else "-",
                           f"{r['naive']['ratio']:.0f}" if r.get("naive") and r["naive"]["ratio"] else "-"]
                        + [_ratio_cell(r.get("reduced_rate", {}).get(k)) for k in ("reduced", "reduced_walking")]
                        + [_ratio_cell(r.get("pose_sharing"))])
        widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
        steal = w.get("cpu_steal_fraction")
        lines.append(f"{w['name']}: {w['description']}; median ms per frame over {report['frames']} frames"
                     + ("" if steal is None else f"; CPU time stolen by the hypervisor: {100 * steal:.0f}%"))
        for k, row in enumerate(rows):
            lines.append("  ".join(cell.rjust(wd) for cell, wd in zip(row, widths)))
            if k == 0:
                lines.append("  ".join("-" * wd for wd in widths))
        lines.append("")
    for key in ("bandwidth_start", "bandwidth_end"):
        bw = report.get(key)
        if bw:
            lines.append(f"{key}: fill {bw['numba_fill_GBps']:.1f} GB/s, non-temporal fill "
                         f"{bw.get('numba_fill_nontemporal_GBps', float('nan')):.1f} GB/s, copy {bw['numba_copy_GBps']:.1f} GB/s "
                         f"(numba), {bw['numpy_copy_GBps']:.1f} GB/s (numpy)")
    for t in report.get("targets", ()):
        v = t["value"]
        lines.append(f"{'met    ' if t['met'] else 'NOT met' if t['met'] is False else 'n/a    '}  {t['target']}: "
                     f"{'-' if v is None else f'{v:.3g}'}")
    return "\n".join(lines)


def _ratio_cell(r) -> str:
    """``total ms (x full rate)`` of a reduced-rate or pose-sharing build's result, "-" without one."""
    if not r:
        return "-"
    x = r["over_full_rate"]
    return f"{r['total_ms']:.3f} ({'-' if x is None else f'{x:.2f}'})"


def plot(report: dict, path) -> None:
    """Per-character cost and skinning throughput against crowd size, one line per workload."""
    try:
        import matplotlib
    except ImportError:
        raise ApiError('the scaling plot needs matplotlib: pip install "oslecs[bench]" (or --no-plot)') from None

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for w in report["workloads"]:
        rs = [r for r in w["results"] if r["n"] > 0]
        line, = ax1.plot([r["n"] for r in rs], [r["per_character_us"] for r in rs], "o-", label=w["name"])
        rb = [r for r in rs if "before" in r]
        if rb:
            ax1.plot([r["n"] for r in rb], [r["before"]["per_character_us"] for r in rb], "x--",
                     color=line.get_color(), alpha=0.6, label=f"{w['name']} (before)")
        ax2.plot([r["n"] for r in rs], [(r["vertices_per_second"] or 0) / 1e6 for r in rs], "o-",
                 color=line.get_color(), label=w["name"])
    ax1.set(xscale="log", yscale="log", xlabel="characters", ylabel="us per character per frame",
            title="whole frame, per character")
    ax2.set(xscale="log", xlabel="characters", ylabel="M skinned vertices / s", title="skinning throughput")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    m = report["machine"]
    fig.suptitle(f"oslecs bench: {m['cpu']}{_target(m)}, {m['numba_threads']['threads']} numba threads "
                 f"({m['numba_threads']['layer']})", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _write(report: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    print(f"wrote {out}")


def _check_counts(**counts) -> None:
    """ApiError naming the first option whose ``(value, least)`` is below its least value."""
    for name, (value, least) in counts.items():
        if value < least:
            raise ApiError(f"bench: --{name} must be >= {least}, got {value}")


def _sizes_and_frames(args, quick_sizes, sizes, quick_frames: int, frames: int) -> tuple:
    """A sized benchmark's ``(sizes, frames)``: the options given, else its quick or full defaults,
    checked (sizes and frames >= 1, warm-up >= 0)."""
    sizes = args.sizes or list(quick_sizes if args.quick else sizes)
    frames = args.frames if args.frames is not None else (quick_frames if args.quick else frames)
    _check_counts(sizes=(min(sizes), 1), frames=(frames, 1), warmup=(args.warmup or 0, 0))
    return sizes, frames


def _report(report: dict, table: str, out) -> int:
    """Print a benchmark's table and write its JSON; the exit status."""
    print(table)
    _write(report, Path(out))
    return 0


def run_from_args(args) -> int:
    """``oslecs bench`` (the arguments of :func:`add_arguments`): run, print, write; the exit status."""
    if getattr(args, "agents", False):
        sizes, frames = _sizes_and_frames(args, (1000,), AGENT_SIZES, 3, 20)
        report = bench_agents(sizes, frames=frames, warmup=3 if args.warmup is None else args.warmup,
                              seed=args.seed, rvo2=not args.no_rvo2)
        return _report(report, format_agents(report), args.out or "benchmarks/results/agents.json")
    if getattr(args, "render", False):
        sizes, frames = _sizes_and_frames(args, (100,), RENDER_SIZES, 2, 3)
        report = bench_render(sizes, resolutions=((640, 360),) if args.quick else ((640, 360), (1280, 720)),
                              frames=frames, warmup=1 if args.warmup is None else args.warmup)
        return _report(report, format_render(report), args.out or "benchmarks/results/render.json")
    if getattr(args, "feet", False):
        sizes, frames = _sizes_and_frames(args, (200,), FEET_SIZES, 3, 30)
        report = bench_feet(sizes, frames=frames, warmup=10 if args.warmup is None else args.warmup,
                            seconds=4.0 if args.quick else 12.0)
        return _report(report, format_feet(report), args.out or "benchmarks/results/feet.json")
    if getattr(args, "skinning", False):
        sizes, frames = _sizes_and_frames(args, (100,), SKINNING_SIZES, 3, 20)
        report = bench_skinning(sizes, frames=frames, warmup=3 if args.warmup is None else args.warmup)
        return _report(report, format_skinning(report), args.out or "benchmarks/results/skinning.json")
    if getattr(args, "propagation", False):
        frames = 60 if args.frames is None else args.frames
        _check_counts(characters=(args.characters, 1), frames=(frames, 1), warmup=(args.warmup or 0, 0))
        report = bench_propagation(args.joints, characters=args.characters, frames=frames,
                                   warmup=5 if args.warmup is None else args.warmup, seed=args.seed)
        return _report(report, format_propagation(report), args.out or "benchmarks/results/propagation.json")
    quick = args.quick
    sizes = args.sizes or list(QUICK_SIZES if quick else DEFAULT_SIZES)
    frames = args.frames if args.frames is not None else (2 if quick else 20)
    warmup = args.warmup if args.warmup is not None else (1 if quick else 3)
    _check_counts(sizes=(min(sizes), 0), frames=(frames, 1), warmup=(warmup, 0))
    model = None
    if args.model:
        model = load(args.model)
    names = args.workloads or (["model"] if model is not None else (["ozz"] if quick else None))
    chosen = workloads(names, model=model, clips=args.clips, seed=args.seed)
    report = bench(chosen, sizes, frames=frames, warmup=warmup, seed=args.seed, before_max=args.before_max,
                   naive_max=min(args.naive_max, 1) if quick else args.naive_max, naive_frames=1 if quick else 2,
                   stream_mb=16 if quick else 256, reduced_max=args.reduced_max, shared_max=args.shared_max)
    report["command"] = " ".join(["oslecs", *sys.argv[1:]]) if sys.argv and "bench" in sys.argv else None
    print(format_table(report))
    out = Path(args.out or "benchmarks/results/pipeline.json")
    _write(report, out)
    md = out.with_suffix(".md")
    tmp = md.with_name(md.name + ".tmp")
    tmp.write_text(markdown(report) + "\n")
    tmp.replace(md)
    print(f"wrote {md}")
    if not args.no_plot:
        plot(report, Path(args.plot))
    return 0

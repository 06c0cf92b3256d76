"""The benchmark harness: median time per stage per frame, at several crowd sizes, per workload.

``oslecs bench`` runs the workloads of :mod:`oslecs.bench_workloads` (CesiumMan one clip, a
synthetic ozz-animation-shaped crowd, Fox two clips, a mixed crowd). For each workload, every
size's worlds are built first and their frames interleaved, a timed frame of each in turn (after
untimed ones, see ``_measure``), so that all sizes are measured on the same (noisy) machine: the
current stages, the previous skinning stage (:mod:`oslecs.bench_reference`, up to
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

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit, prange

from systems._simd import WIDTH, address, store_fence, store_line

from .errors import ApiError

DEFAULT_SIZES = (1, 10, 100, 1000, 4000, 10000)
QUICK_SIZES = (1, 10)
PROPAGATION_JOINTS = (19, 31, 100)
OUTPUT_COLUMNS = ("vertices", "normals")


def default_model_path() -> Path | None:
    """Fox.glb from the shared assets (two locomotion clips), when that folder is there."""
    from .bench_workloads import asset_root

    root = asset_root()
    path = root / "gltf" / "khronos" / "Fox.glb" if root else None
    return path if path is not None and path.is_file() else None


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
    p.add_argument("--characters", type=int, default=1000,
                   help="characters, each with one post-effect, for --propagation (default: %(default)s)")
    p.add_argument("--joints", nargs="+", type=int, default=list(PROPAGATION_JOINTS), metavar="J",
                   help="skeleton sizes for --propagation (default: %(default)s)")


# -- bandwidth ----------------------------------------------------------------------------------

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


# -- the pipeline -------------------------------------------------------------------------------

def _frame(world, tables, dt, stages, samples):
    """One frame of ``stages``; a stage whose name starts with "_" runs untimed (the harness's own work)."""
    world.time += dt
    for table in tables:
        table.time = world.time
        if table.count:
            for name, stage in stages:
                if name[0] == "_":
                    stage(table, dt)
                    continue
                t0 = time.perf_counter()
                stage(table, dt)
                samples[name] += time.perf_counter() - t0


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


def _walk(table, dt):
    """Move every character (the harness's walking crowd): 1 m/s along x."""
    table.columns["placement"][: table.count, 0, 3] += np.float32(dt)


def _memory(tables) -> dict:
    """Bytes per character (runtime state and skinned output separately) and shared bytes per model."""
    from systems.columns import column_specs

    state = output = 0
    before = 0
    shared = 0
    chars = sum(t.count for t in tables)
    for t in tables:
        rt = t.runtime
        specs = column_specs(t.layers, rt.num_joints, rt.num_palette, rt.num_vertices)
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
    """Interleave frames of every (label, world, tables, stages) in ``builds``; medians in ms.

    Each build's turn is untimed frames (at least one, and at least ``settle_ms`` of them) and one
    timed frame: the timed frame sees its own data in the caches and the threads awake, as in a
    loop of frames of one crowd (the steady state the figures describe), while the turns of all
    builds alternate in time. One settling frame was not enough for a small crowd after the large
    ones and the output fills: measured (Zen 3, 100 characters interleaved with 1,000, 10,000 and
    their fills, one run per count of settling frames), a frame of 100 took 1.08x (CesiumMan,
    8.7 against 8.0 us per character), 1.16x (mixed, 12.0 against 10.3) and 1.4x (Fox, 6.8
    against 4.8) as long after one settling frame as after 6 or 10 (which agreed within 2%); the
    ozz-like crowd 0.98x; 1,000 and 10,000 characters within 5% either way. 5 ms is 6 frames of
    100 CesiumMan, and one of 1,000."""
    totals = {label: [] for label, *_ in builds}
    per_stage = {label: {name: [] for name, _ in stages if name[0] != "_"} for label, _, _, stages in builds}
    for f in range(warmup + frames):
        for label, world, tables, stages in builds:
            samples = {name: 0.0 for name, _ in stages if name[0] != "_"}
            start = time.perf_counter()
            settled = 0
            while settled == 0 or (time.perf_counter() - start) * 1e3 < settle_ms:
                _frame(world, tables, dt, stages, dict(samples))
                settled += 1
            _frame(world, tables, dt, stages, samples)
            if f >= warmup:
                totals[label].append(sum(samples.values()))
                for name, v in samples.items():
                    per_stage[label][name].append(v)
    return {label: {"total_ms": float(np.median(totals[label]) * 1e3),
                    "stages_ms": {k: float(np.median(v) * 1e3) for k, v in per_stage[label].items()},
                    "frames_ms": [t * 1e3 for t in totals[label]]}
            for label in totals}


def bench_workload(workload, sizes, *, frames=20, warmup=3, dt=1 / 30, seed=0, before_max=1000,
                   naive_max=100, naive_frames=2, reduced_max=10000, shared_max=10000) -> dict:
    """Per-size medians of ``workload`` (see the module docstring); a JSON-ready dict."""
    from systems.pose_sharing import shared_count
    from systems.schedule import FRAME

    from .bench_reference import skin_before
    from .bench_workloads import Workload, build_world, split

    # Every size's worlds are built first and their frames interleaved (settling frames and a
    # timed frame of each build in turn, see _measure), so the per-character costs of different
    # sizes see the same machine.
    sizes = list(dict.fromkeys(sizes))  # each size once: it labels its builds
    builds, worlds, shared_tables = [], {}, {}
    need = 0
    for n in sizes:
        world, tables = build_world(workload, n, seed)
        worlds[n] = tables
        builds.append((f"{n}:after", world, tables, FRAME))
        if n <= before_max:
            w2, t2 = build_world(workload, n, seed)
            bufs = {id(t): np.zeros((max(t.count, 1), t.runtime.num_palette, 3, 4), np.float32) for t in t2}
            old = [(name, stage) if name != "skin_meshes" else
                   (name, lambda table, dt=0.0, bufs=bufs: skin_before(table, bufs[id(table)])) for name, stage in FRAME]
            builds.append((f"{n}:before", w2, t2, old))
        if 1 <= n <= reduced_max:
            for label, stages in (("reduced", FRAME), ("reduced_walking", (("_walk", _walk),) + FRAME)):
                w4, t4 = build_world(workload, n, seed)
                _reduce_rates(w4, t4)
                builds.append((f"{n}:{label}", w4, t4, stages))
        if 1 <= n <= shared_max:
            w5, t5 = build_world(workload, n, seed)
            _share_poses(w5, t5, dt)
            shared_tables[n] = t5
            builds.append((f"{n}:shared", w5, t5, FRAME))
        if len(workload.groups) > 1:  # the same counts of each model, one model per world
            for g, count in zip(workload.groups, split(n, workload.groups)):
                w3, t3 = build_world(Workload(g.model.name, "", [g]), count, seed)
                builds.append((f"{n}:alone:{g.model.name}", w3, t3, FRAME))
        need = max(need, 6 * sum(t.count * t.runtime.num_vertices for t in tables))
    fill = np.zeros(need, np.float32)  # write-only fills of each size's output bytes, in one buffer
    for n in sizes:
        a = fill[: 6 * sum(t.count * t.runtime.num_vertices for t in worlds[n])]
        builds.append((f"{n}:fill", _Clock(), [_FillTable()], (("fill", lambda table, dt, a=a: _fill(a, 1.0)),)))
        builds.append((f"{n}:fill_nt", _Clock(), [_FillTable()],
                       (("fill", lambda table, dt, a=a: _fill_streaming(a, np.float32(1.0))),)))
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


class _Clock:
    time = 0.0


class _FillTable:
    count = 1
    time = 0.0


def _naive(workload, n, seed, dt, frames) -> dict:
    """Time the naive numpy pipeline on the workload's crowd of ``n``, after checking one frame
    against the kernels (largest vertex difference)."""
    from .bench_reference import NaivePipeline
    from .bench_workloads import build_world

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
    report["machine"] = _machine()  # after the kernels ran: numba knows its threading layer then
    report["targets"] = targets(report)
    return report


def bench_pipeline(model, sizes, *, clips=None, frames=20, warmup=3, dt=1 / 30, seed=0, **options) -> dict:
    """One model file's workload (``clips``: one or two; default its first two) at ``sizes``."""
    from .bench_workloads import workloads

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


def format_table(report: dict) -> str:
    lines = []
    for w in report["workloads"]:
        stage_names = list(w["results"][0]["stages_ms"]) if w["results"] else []
        short = [s.replace("apply_", "").replace("_effects", "").replace("_clips", "").replace("_layers", "")
                 .replace("advance_", "").replace("_meshes", "") for s in stage_names]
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
    import matplotlib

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
    from .bench_report import _target

    fig.suptitle(f"oslecs bench: {m['cpu']}{_target(m)}, {m['numba_threads']['threads']} numba threads "
                 f"({m['numba_threads']['layer']})", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _machine() -> dict:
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


def _check_counts(**counts) -> None:
    """ApiError naming the first option whose ``(value, least)`` is below its least value."""
    for name, (value, least) in counts.items():
        if value < least:
            raise ApiError(f"bench: --{name} must be >= {least}, got {value}")


def run_from_args(args) -> int:
    from .bench_workloads import workloads

    if getattr(args, "propagation", False):
        frames = 60 if args.frames is None else args.frames
        _check_counts(characters=(args.characters, 1), frames=(frames, 1), warmup=(args.warmup or 0, 0))
        report = bench_propagation(args.joints, characters=args.characters, frames=frames,
                                   warmup=5 if args.warmup is None else args.warmup, seed=args.seed)
        print(format_propagation(report))
        _write(report, Path(args.out or "benchmarks/results/propagation.json"))
        return 0
    quick = args.quick
    sizes = args.sizes or list(QUICK_SIZES if quick else DEFAULT_SIZES)
    frames = args.frames if args.frames is not None else (2 if quick else 20)
    warmup = args.warmup if args.warmup is not None else (1 if quick else 3)
    _check_counts(sizes=(min(sizes), 0), frames=(frames, 1), warmup=(warmup, 0))
    model = None
    if args.model:
        from .formats import load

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
    from .bench_report import markdown

    md = out.with_suffix(".md")
    tmp = md.with_name(md.name + ".tmp")
    tmp.write_text(markdown(report) + "\n")
    tmp.replace(md)
    print(f"wrote {md}")
    if not args.no_plot:
        plot(report, Path(args.plot))
    return 0

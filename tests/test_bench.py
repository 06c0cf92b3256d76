"""The benchmark harness runs end to end and writes its JSON and plot (timings are not asserted)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from benchmarks.harness import bench, bench_pipeline, format_table
from benchmarks.machine import stream
from benchmarks.reference import NaivePipeline
from benchmarks.workloads import Group, Workload, build_world, ozz_like_model, split, workloads
from oslecs.cli import main
from tests.shared import asset
from systems.schedule import FRAME
from tests.synth import random_model

STAGES = {s.name for s in FRAME}  # every stage of the frame is timed


def test_bench_pipeline_report_shape():
    model = random_model(0, clips=2)
    report = bench_pipeline(model, [0, 1, 5], frames=2, warmup=1, naive_max=1, naive_frames=1, stream_mb=1)
    (w,) = report["workloads"]
    assert [r["n"] for r in w["results"]] == [0, 1, 5]
    r = w["results"][1]
    assert set(r["stages_ms"]) == STAGES and set(r["before"]["stages_ms"]) == STAGES
    assert r["memory"]["output_bytes_per_character"] == model.mesh.num_vertices * 24
    assert r["memory"]["state_bytes_per_character"] > 0
    assert r["naive"]["max_vertex_difference"] < 1e-3
    assert "naive" not in w["results"][2] and r["fill_ms"] >= 0 and r["streaming_fill_ms"] >= 0
    assert {"numba_fill_GBps", "numba_fill_nontemporal_GBps", "numba_copy_GBps",
            "numpy_copy_GBps"} <= set(report["bandwidth_start"])
    assert "skin" in format_table(report)
    red = w["results"][2]["reduced_rate"]  # 5 characters at rates 1, 1, 2, 4, 4
    assert red["posing_work_fraction"] == 0.5 and "reduced_rate" not in w["results"][0]
    for label in ("reduced", "reduced_walking"):
        assert set(red[label]["stages_ms"]) == STAGES and red[label]["over_full_rate"] > 0
    assert "walking ms (x)" in format_table(report)
    shared = w["results"][2]["pose_sharing"]  # every character sharing, at a step of one frame
    assert set(shared["stages_ms"]) == STAGES and shared["over_full_rate"] > 0
    assert shared["characters"] == 5 and 1 <= shared["poses"] <= 5 and "pose_sharing" not in w["results"][0]
    assert "shared ms (x)" in format_table(report)
    from benchmarks.report import markdown

    md = markdown(report)
    assert "### pose sharing" in md and "### reduced update rates" in md and "### targets" in md
    steal = w["cpu_steal_fraction"]
    assert steal is None or 0 <= steal <= 1


def test_paired_ratio_is_the_median_of_frame_by_frame_ratios():
    from benchmarks.harness import paired_ratio

    # the machine twice as slow in the last two rounds: every round's ratio is 2
    assert paired_ratio([2, 2, 2, 8, 8], [1, 1, 1, 4, 4]) == 2.0
    assert paired_ratio([1, 4, 4], [1, 1, 4]) == 1.0  # (the ratio of the medians would be 4)
    assert paired_ratio([], []) is None and paired_ratio([1, 2], [1, 0]) is None and paired_ratio([1], [1, 1]) is None


def test_each_timed_frame_follows_settling_frames_of_its_own_build():
    """A build's timed frame comes after at least one untimed frame of it and at least settle_ms of
    them, with no other build's frame in between; only the timed frames are counted."""
    import time

    from benchmarks.harness import _measure, timed_call

    log = []

    def stage(label, ms):
        def run():
            log.append((label, time.perf_counter()))
            end = time.perf_counter() + ms / 1e3
            while time.perf_counter() < end:
                pass
        return run

    builds = [(label, *timed_call("work", stage(label, ms))) for label, ms in (("fast", 0.2), ("slow", 3.0))]
    timed = _measure(builds, frames=3, warmup=1, dt=0.1, settle_ms=2.0)
    assert all(len(timed[label]["frames_ms"]) == 3 for label in ("fast", "slow"))
    turns = []  # consecutive frames of one build
    for label, t in log:
        if turns and turns[-1][0] == label:
            turns[-1][1].append(t)
        else:
            turns.append((label, [t]))
    assert [label for label, _ in turns] == ["fast", "slow"] * 4
    for label, times in turns:
        assert len(times) >= 2  # settling frames, then the timed one
        assert (times[-1] - times[0]) * 1e3 >= 2.0  # the settling frames took settle_ms at least
    assert max(len(t) for label, t in turns if label == "slow") == 2  # a slow frame: one settling frame


def test_steal_fraction():
    from benchmarks.machine import _cpu_times, steal_fraction

    assert steal_fraction((10, 1000), (60, 2000)) == 0.05
    assert steal_fraction(None, (1, 2)) is None and steal_fraction((5, 100), (5, 100)) is None
    now = _cpu_times()
    assert now is None or (0 <= now[0] <= now[1])


def test_reduced_rate_builds_pose_the_expected_share():
    from benchmarks.harness import _reduce_rates

    world, tables = build_world(Workload("ozz", "", [Group(ozz_like_model(0, joints=19, vertices=30), ("walk",))]), 400)
    _reduce_rates(world, tables)
    rates = world.update_rates(tables[0].model)
    assert np.array_equal(np.bincount(rates), [0, 100, 100, 0, 200])
    posed = 0
    for _ in range(8):
        world.step(1 / 30)
        posed += int(tables[0].columns["update_due"][:400].sum())
    assert posed == 8 * 200  # half the posing work


def test_ozz_like_model_shape():
    m = ozz_like_model(0)
    assert m.skeleton.num_joints == 67 and m.mesh.num_vertices == 3934 and m.mesh.max_influences == 4
    assert np.all(m.mesh.influence_weights > 0) and set(m.clips) == {"walk", "run"}
    np.testing.assert_allclose(m.mesh.influence_weights.sum(axis=1), 1.0, rtol=1e-5)


def test_split_and_mixed_world():
    small = ozz_like_model(1, joints=25, vertices=50, influences=2)
    big = ozz_like_model(2, joints=31, vertices=80)
    wl = Workload("mixed", "", [Group(small, ("walk", "run"), 0.5), Group(big, ("walk",), 0.5, effects=True)])
    assert split(5, wl.groups) == [3, 2] and sum(split(1001, wl.groups)) == 1001
    _, tables = build_world(wl, 7, seed=3)
    assert [t.count for t in tables] == [4, 3] and len(tables[1].effects) == 2
    report = bench([wl], [4], frames=1, warmup=0, naive_max=4, naive_frames=1, stream_mb=1)
    r = report["workloads"][0]["results"][0]
    assert set(r["alone_total_ms"]) == {small.name, big.name} and r["mixed_over_alone"] > 0
    assert r["naive"]["max_vertex_difference"] < 1e-3  # effects included


def test_naive_pipeline_matches_the_kernels_over_frames():
    wl = workloads(["ozz"])[0]
    world, (table,) = build_world(wl, 3, seed=1)
    naive = NaivePipeline(table)
    for _ in range(3):
        world.step(0.05)
        naive.step(0.05, world.time)
    np.testing.assert_allclose(world.vertices(table.model), naive.vertices, atol=2e-4)
    np.testing.assert_allclose(world.normals(table.model), naive.normals, atol=2e-3)


@pytest.mark.parametrize("length", [0, 5, 16, 1000])
@pytest.mark.parametrize("offset", [0, 1, 3, 15])
def test_streaming_fill_writes_every_element_and_nothing_else(length, offset):
    from benchmarks.machine import _fill_streaming

    raw = np.zeros(length + 64, np.float32)
    _fill_streaming(raw[offset: offset + length], np.float32(7.0))
    expect = np.zeros_like(raw)
    expect[offset: offset + length] = 7.0
    np.testing.assert_array_equal(raw, expect)


def test_stream_reports_bandwidth():
    bw = stream(1, repeats=2)
    assert bw["numba_copy_GBps"] > 0 and bw["megabytes"] == 1


def test_bench_cli_writes_json_and_plot(tmp_path, capsys):
    out = tmp_path / "r" / "bench.json"
    png = tmp_path / "p" / "scaling.png"
    path = asset("gltf/khronos/Fox.glb")
    assert main(["bench", "--model", str(path), "--clips", "Walk", "Run", "--quick", "--sizes", "2",
                 "--out", str(out), "--plot", str(png)]) == 0
    report = json.loads(out.read_text())
    (w,) = report["workloads"]
    assert w["name"] == "model" and w["models"][0]["name"] == "Fox" and w["models"][0]["clips"] == ["Walk", "Run"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "r" / "bench.md").read_text()  # the Markdown tables, beside the JSON
    assert "### model: Fox" in md and "| 2 |" in md and "### targets" in md and "### bandwidth" in md
    assert not list((tmp_path / "r").glob("*.tmp"))
    assert main(["bench", "--model", str(path), "--clips", "Walk", "Nope", "--out", str(out)]) == 2
    assert "Nope" in capsys.readouterr().err


def test_bench_quick_default_is_synthetic(tmp_path):
    out = tmp_path / "q.json"
    assert main(["bench", "--quick", "--sizes", "1", "--out", str(out), "--no-plot"]) == 0
    report = json.loads(out.read_text())
    assert [w["name"] for w in report["workloads"]] == ["ozz"]
    assert {t["target"] for t in report["targets"]}
    # what the code was compiled for ("AMD EPYC" names Zen 3 and Zen 4 alike), in the JSON and the tables
    machine = report["machine"]
    assert machine["cpu_target"] and machine["vector_isa"] in ("AVX-512", "AVX2", "no AVX2")
    assert f"({machine['cpu_target']}, {machine['vector_isa']})" in out.with_suffix(".md").read_text()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file() and not os.environ.get("NUMBA_CPU_NAME") and not os.environ.get("NUMBA_CPU_FEATURES"):
        flags = next((line.split(":", 1)[1].split() for line in cpuinfo.read_text().splitlines()
                      if line.startswith("flags")), None)
        if flags is not None:  # x86: the vector ISA reported agrees with the CPU flags Linux lists
            want = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
            assert machine["vector_isa"] == want


@pytest.mark.parametrize("argv, message", [
    (["--sizes", "1", "--frames", "0"], "--frames must be >= 1, got 0"),  # 0 was taken as "the default"
    (["--sizes", "1", "-3"], "--sizes must be >= 0, got -3"),
    (["--sizes", "1", "--warmup", "-1"], "--warmup must be >= 0, got -1"),
    (["--propagation", "--frames", "0"], "--frames must be >= 1, got 0"),
    (["--propagation", "--characters", "0"], "--characters must be >= 1, got 0"),
])
def test_bench_rejects_counts_out_of_range_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "r.json"
    assert main(["bench", "--quick", *argv, "--out", str(out), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def _fused_prototype():
    # imported once for both tests: its kernels are compiled without a cache, once per process
    from benchmarks import bench_fused_frame

    return bench_fused_frame


def test_the_fused_frame_prototype_gives_the_stages_results_bit_for_bit():
    # benchmarks/bench_fused_frame.py times the frame as one parallel region against the stages;
    # its figures mean something only if it computes the same thing (odd halves: 18 and 19 rows,
    # a block and singles each)
    proto = _fused_prototype()
    workload = Workload("synthetic", "", [Group(random_model(5, joints=9, vertices=70), ("c0", "c1"))])
    diff = proto.check(workload, n=37, frames=3)
    assert set(diff) == {"vertices", "normals", "world_matrices", "layer_sample_time"}
    assert all(v == 0 for v in diff.values()), diff


def test_the_fused_frame_prototype_writes_its_results(tmp_path, capsys):
    asset("gltf/khronos/Fox.glb")
    out = tmp_path / "fused.json"
    assert _fused_prototype().main(["--workloads", "fox", "--sizes", "2", "20", "--rounds", "1",
                                    "--out", str(out)]) == 0
    report = json.loads(out.read_text())["workloads"]["fox"]
    assert set(report) == {"stages", "stages_core", "fused"}
    for r in report.values():
        per = r["per_character_us"]
        assert set(per) == {"2", "20"} and all(v > 0 for v in per.values())
        assert r["spread"] == pytest.approx(max(per.values()) / min(per.values()))
    assert "spread" in capsys.readouterr().out and not list(tmp_path.glob("*.tmp"))


def test_bench_render_times_each_phase_with_lod_off_and_on(tmp_path, capsys):
    out = tmp_path / "render.json"
    assert main(["bench", "--render", "--quick", "--sizes", "6", "--frames", "1", "--warmup", "0",
                 "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    rows = report["rows"]
    assert {(r["view"], r["lod"]) for r in rows} == {("whole", "off"), ("whole", "on"), ("inside", "off"),
                                                       ("inside", "on")}
    for r in rows:
        assert r["characters"] == 6 and r["resolution"] == "640x360"
        assert all(r[k] >= 0 for k in ("animation", "skinning", "culling", "upload", "draw", "readback", "encoding"))
        assert r["draw"] > 0 and 0 <= r["drawn"] <= 6
        assert (r["culling"] == 0) == (r["lod"] == "off")
        if r["lod"] == "on":  # its last frame against the same frame at full detail
            assert 0 < r["ssim"] <= 1 and 0 <= r["iou"] <= 1 and r["mae"] >= 0
    assert [r["instanced"] for r in report["sharing"]] == [False, True]
    printed = capsys.readouterr().out
    assert "| 6 | 640x360 | whole | off |" in printed and "Pose sharing" in printed
    assert main(["bench", "--render", "--sizes", "0", "--out", str(tmp_path / "x.json")]) == 2


def test_bench_skinning_times_both_methods_on_the_same_crowds(tmp_path, capsys):
    out = tmp_path / "skinning.json"
    assert main(["bench", "--skinning", "--sizes", "3", "--frames", "2", "--warmup", "1", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert rows and {r["characters"] for r in rows} == {3}
    for r in rows:
        assert r["linear_ms"] > 0 and r["dual_quaternion_ms"] > 0 and r["ratio"] > 0
    printed = capsys.readouterr().out
    assert "| procedural humanoid | 3 |" in printed and "| humanoid + 8 targets | 3 | 8 |" in printed

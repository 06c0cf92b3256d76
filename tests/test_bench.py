"""The benchmark harness runs end to end and writes its JSON (timings are not asserted)."""

import json

from oslecs.bench import bench_pipeline, format_table
from oslecs.cli import main
from tests.shared import asset
from tests.synth import random_model


def test_bench_pipeline_report_shape():
    model = random_model(0, clips=2)
    report = bench_pipeline(model, [0, 1, 5], frames=2, warmup=1)
    assert [r["n"] for r in report["results"]] == [0, 1, 5]
    assert set(report["results"][1]["stages_ms"]) == {"advance_clocks", "sample_clips", "blend_layers",
                                                      "apply_pre_effects", "local_to_model", "apply_post_effects",
                                                      "skin_meshes"}
    assert "skin_meshes" in format_table(report)


def test_bench_cli_writes_json(tmp_path, capsys):
    out = tmp_path / "r" / "bench.json"
    path = asset("gltf/khronos/Fox.glb")
    assert main(["bench", "--model", str(path), "--clips", "Walk", "Run", "--sizes", "2", "--frames", "2",
                 "--warmup", "1", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["model"] == "Fox" and report["clips"] == ["Walk", "Run"]
    assert main(["bench", "--model", str(path), "--clips", "Walk", "Nope", "--out", str(out)]) == 2
    assert "Nope" in capsys.readouterr().err

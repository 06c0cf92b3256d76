"""The command line: ``oslecs info`` output and exit statuses, ``python -m oslecs``."""

import subprocess
import sys

import pytest

from oslecs.cli import main
from tests.shared import asset


def test_info_lists_joints_clips_and_mesh(capsys):
    assert main(["info", str(asset("gltf/khronos/Fox.glb"))]) == 0
    out = capsys.readouterr().out
    assert "joints: 26" in out and "b_Hip_01" in out
    assert "Walk: 0.7083 s" in out and "Run: 1.158 s" in out
    assert "mesh: 1728 vertices, 576 triangles" in out


def test_info_lists_morph_targets(capsys):
    assert main(["info", "--brief", str(asset("gltf/khronos/SimpleMorph/SimpleMorph.gltf"))]) == 0
    out = capsys.readouterr().out
    assert "animation_0: 4 s, 5 frames, 0 joints animated, 2 morph weights" in out
    assert "morph targets: 2 (moving 1 of the 3 vertices)" in out and "0: 1 vertices, default weight 0.5" in out


def test_info_bvh_frames_and_brief(capsys):
    assert main(["info", "--brief", str(asset("bvh/cmu_motionbuilder/walk.bvh"))]) == 0
    out = capsys.readouterr().out
    assert "walk: 2.858 s, 344 frames" in out
    assert "LeftUpLeg" not in out


@pytest.mark.parametrize("content, name", [(b"", "empty.bvh"), (b"HIERARCHY\nROOT x\n{\n", "cut.bvh"),
                                           (b"not json", "bad.gltf"), (b"MD5Version 9\n", "old.md5mesh"),
                                           (b"abc", "model.obj")])
def test_info_bad_file_one_line_exit_2(tmp_path, capsys, content, name):
    path = tmp_path / name
    path.write_bytes(content)
    assert main(["info", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and lines[0].startswith("oslecs info: error:")


def test_info_missing_file_and_directory(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope.glb")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == 2
    assert "directory" in capsys.readouterr().err


def test_python_dash_m_and_help():
    done = subprocess.run([sys.executable, "-m", "oslecs", "info", "--help"], capture_output=True, text=True)
    assert done.returncode == 0 and "example:" in done.stdout
    done = subprocess.run([sys.executable, "-m", "oslecs"], capture_output=True, text=True)
    assert done.returncode == 2 and "info" in done.stdout


def test_verbose_prints_the_librarys_diagnostics_and_only_then(capsys):
    path = str(asset("gltf/khronos/Fox.glb"))
    assert main(["-vv", "info", path, "--brief"]) == 0
    assert f"oslecs.formats: loaded {path} in " in capsys.readouterr().err
    assert main(["info", path, "--brief"]) == 0  # the handler went with the call
    assert "oslecs.formats" not in capsys.readouterr().err


def test_bench_without_its_harness_says_why(monkeypatch, capsys):
    import oslecs.cli

    monkeypatch.setattr(oslecs.cli, "_harness", lambda: None)  # an installed package: no benchmarks/
    assert main(["bench", "--quick", "--sizes", "1"]) == 2
    assert "benchmark harness of a source checkout" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["info", "x.glb", "--nope"])  # other commands still refuse unknown options
    assert "unrecognized arguments: --nope" in capsys.readouterr().err

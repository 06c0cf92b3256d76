"""Rendering on a Dask LocalCluster (oslecs.distributed): every frame is the single-process run's,
whatever the workers and chunks; MP4 chunks join into one video; a worker killed mid-chunk costs
nothing but time; a chunk that fails on every try ends the run with an error and no output."""

import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("distributed", reason="the distributed extra (dask[distributed]) is not installed")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::ResourceWarning",
                                        "ignore::UserWarning", "ignore::RuntimeWarning")

SCENE = """[models.p]
path = "procedural:humanoid"
[[crowd]]
model = "p"
count = 6
clip = "walk"
time = {uniform = [0, 1]}
placement = {kind = "random", size = [6, 6]}
facing = "random"
travel = 1.0
[camera]
mode = "orbit"
target = [0, 1, 0]
radius = 7
height = 2.5
period = 4
[output]
duration = FRAMES_S
fps = 30
resolution = [96, 64]
"""


def _scene(tmp_path, frames=12, extra=""):
    path = tmp_path / "crowd.toml"
    path.write_text(extra + SCENE.replace("FRAMES_S", repr(frames / 30)))
    return path


def _single(path, out):
    from oslecs.runner import run_scene
    from oslecs.scene import read_scene

    run_scene(read_scene(path), out=out, quiet=True)
    return sorted(out.glob("*.png"))


def test_frames_are_the_single_process_frames_whatever_the_workers_and_chunks(tmp_path):
    from oslecs.distributed import run_distributed
    from oslecs.scene import read_scene

    path = _scene(tmp_path, 14)
    want = _single(path, tmp_path / "single")
    assert len(want) == 14
    for workers, chunk in ((2, 3), (1, 5)):
        out = tmp_path / f"dist-{workers}-{chunk}"
        report = run_distributed(read_scene(path), out=out, workers=workers, chunk_frames=chunk, quiet=True)
        got = sorted(out.glob("*.png"))
        assert [f.name for f in got] == [f.name for f in want]
        assert all(a.read_bytes() == b.read_bytes() for a, b in zip(want, got)), (workers, chunk)
        assert len(report["chunks"]) == -(-14 // chunk) and len(report["workers"]) == workers
        assert sum(w["frames"] for w in report["workers"].values()) == 14
    # a range of frames: the single-process run's --frames 5:11
    from oslecs.runner import run_scene

    run_scene(read_scene(path), out=tmp_path / "part", frames=(5, 11), quiet=True)
    run_distributed(read_scene(path), out=tmp_path / "dpart", frames=(5, 11), workers=2, chunk_frames=2, quiet=True)
    a, b = sorted((tmp_path / "part").glob("*.png")), sorted((tmp_path / "dpart").glob("*.png"))
    assert len(a) == 6 and all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b))
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_mp4_chunks_join_into_one_video(tmp_path):
    import imageio.v3 as iio

    from oslecs.distributed import run_distributed
    from oslecs.scene import read_scene

    path = _scene(tmp_path, 12)
    want = [np.asarray(iio.imread(f)) for f in _single(path, tmp_path / "single")]
    out = tmp_path / "crowd.mp4"
    run_distributed(read_scene(path), out=out, workers=2, chunk_frames=4, quiet=True)
    frames = iio.imread(out)
    assert frames.shape == (12, 64, 96, 3)
    for a, b in zip(want, frames):  # H.264 at crf 18: close to the lossless frames
        assert np.mean(np.abs(a.astype(int) - b.astype(int))) < 4.0


def test_a_worker_killed_mid_chunk_costs_only_time(tmp_path):
    from oslecs.distributed import run_distributed
    from oslecs.scene import read_scene

    path = _scene(tmp_path, 30)
    want = _single(path, tmp_path / "single")
    out = tmp_path / "dist"
    killed, result = [], {}

    def kill_one():  # the first chunk a worker writes: its temporary names the worker's process
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for partial in tmp_path.glob(".dist.partial-*.chunks/.chunk_*.partial-*"):
                pid = int(partial.name.split(".partial-")[1].split("-")[0])
                if pid != os.getpid():
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.005)

    thread = threading.Thread(target=kill_one)
    thread.start()
    try:
        result["report"] = run_distributed(read_scene(path), out=out, workers=2, chunk_frames=3, quiet=True)
    finally:
        thread.join()
    assert killed, "no chunk was caught in progress"
    got = sorted(out.glob("*.png"))
    assert len(got) == 30 and all(a.read_bytes() == b.read_bytes() for a, b in zip(want, got))
    assert all(c["pid"] != killed[0] for c in result["report"]["chunks"])  # its chunk was done again elsewhere


PLUGIN = '''
from numba import njit
from oslecs.effects import EffectKind


@njit
def hold(time, phase, params, k, joint_data, translation, rotation, scale):
    if time > 0.2:
        raise ValueError("breath held too long")


def first_joint(skeleton):
    return [skeleton.names[0]]


EFFECT_KINDS = [EffectKind("hold", "pre", hold, default_joints=first_joint)]
'''


def test_a_chunk_that_fails_on_every_try_ends_the_run_with_no_output(tmp_path):
    from oslecs.distributed import run_distributed
    from oslecs.errors import ApiError
    from oslecs.scene import read_scene

    (tmp_path / "hold.py").write_text(PLUGIN)
    path = _scene(tmp_path, 12, extra='[scene]\neffects = ["hold.py"]\n')
    text = path.read_text().replace('travel = 1.0\n', 'travel = 1.0\n[[crowd.effects]]\nkind = "hold"\n')
    path.write_text(text)
    out = tmp_path / "never.mp4"
    with pytest.raises(ApiError, match=r"frames \d+:\d+ failed on every try \(2\): "):
        run_distributed(read_scene(path), out=out, workers=2, chunk_frames=4, retries=1, quiet=True)
    assert not out.exists() and not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_the_command_line_runs_on_workers_and_refuses_what_it_cannot_do(tmp_path, capsys):
    from oslecs.cli import main

    path = _scene(tmp_path, 6)
    assert main(["run", str(path), "--workers", "2", "--out", str(tmp_path / "frames")]) == 0
    out = capsys.readouterr()
    assert "6 frames" in out.out and "worker" in out.out
    assert len(list((tmp_path / "frames").glob("*.png"))) == 6
    assert main(["run", str(path), "--chunk-frames", "3", "--out", str(tmp_path / "x")]) == 2
    assert "only with --workers" in capsys.readouterr().err
    assert main(["run", str(path), "--ship-assets", "--out", str(tmp_path / "x")]) == 2
    assert "--ship-assets: only with --workers" in capsys.readouterr().err
    assert main(["run", str(path), "--workers", "2", "--out", str(tmp_path / "x.gif")]) == 2
    assert "writes MP4 or a folder of PNG frames" in capsys.readouterr().err
    assert main(["run", str(path), "--workers", "0", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x.gif").exists() and not (tmp_path / "y").exists()


def test_shipped_assets_are_read_from_the_workers_own_copies(tmp_path):
    """--ship-assets: the workers read the model (and the scene) from the bytes the client sent."""
    import shutil

    from oslecs.distributed import files_read, run_distributed
    from oslecs.scene import read_scene
    from tests.shared import asset

    shutil.copy(asset("gltf/khronos/CesiumMan.glb"), tmp_path / "man.glb")
    path = tmp_path / "man.toml"
    path.write_text(SCENE.replace('path = "procedural:humanoid"', 'path = "man.glb"').replace('clip = "walk"\n', "")
                    .replace("FRAMES_S", repr(8 / 30)))
    _, files = files_read(read_scene, path)
    assert (tmp_path / "man.glb").resolve() in files and path.resolve() in files
    assert not [f for f in files if f.suffix == ".py"]
    want = _single(path, tmp_path / "single")
    report = run_distributed(read_scene(path), out=tmp_path / "dist", workers=2, chunk_frames=3, ship_assets=True,
                             quiet=True)
    got = sorted((tmp_path / "dist").glob("*.png"))
    assert len(got) == 8 and all(a.read_bytes() == b.read_bytes() for a, b in zip(want, got))
    assert report["shipped_bytes"] >= (tmp_path / "man.glb").stat().st_size
    for chunk in report["chunks"]:
        assert "oslecs-shipped-" in chunk["models"]["p"], chunk["models"]

"""The same scene and seed give byte-identical frames: across runs, with 1 or 2 numba threads, and
rendered whole or in ``--frames A:B`` chunks.

Each run is a real ``oslecs run`` in its own process, writing PNG frames; the scene uses the
features that draw random numbers or run in parallel (seeded placements, distributions, effects,
actions, a carried prop, update rates and pose sharing by distance, travel, an orbiting camera).
"""

import os
import subprocess
import sys

import pytest

SCENE = """
[scene]
seed = 7
[models.p]
path = "procedural:humanoid"
[models.lamp]
path = "procedural:lantern"
[[crowd]]
model = "p"
count = 24
clip = {choice = ["walk", "idle"], weights = [3, 1]}
time = {uniform = [0, 1]}
speed = {normal = [1, 0.1], clip = [0.8, 1.2]}
travel = 0.8
placement = {kind = "random", size = [8, 6], min_spacing = 0.8}
facing = "random"
tint = {choice = [[1, 0.5, 0.5], [0.5, 1, 0.5], [0.5, 0.5, 1]]}
tint_jitter = 0.2
[[crowd.effects]]
kind = "jitter"
amplitude = {uniform = [0, 5]}
[[crowd.effects]]
kind = "sway"
amplitude = {choice = [0, 4]}
frequency = {uniform = [0.3, 0.6]}
[[crowd.actions]]
clip = "wave"
fraction = 0.4
at = {uniform = [0, 0.2]}
mask = {subtree = "RightShoulder"}
[[crowd.attachments]]
model = "lamp"
joint = "RightHand"
fraction = 0.5
[camera]
mode = "orbit"
period = 2
[level_of_detail]
distances = [6]
update_every = [1, 2]
share_step = [0, 0.05]
[output]
path = "frames"
resolution = [96, 64]
duration = 0.3
"""


def render(tmp_path, name, threads, frames=None):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    out = tmp_path / name
    cmd = [sys.executable, "-m", "oslecs", "run", str(scene), "--out", str(out), "--quiet"]
    if frames:
        cmd += ["--frames", frames]
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    return render(tmp_path_factory.mktemp("whole"), "frames", threads=2)


def test_a_second_run_gives_the_same_bytes(whole, tmp_path):
    assert len(whole) == 9 and len(set(whole.values())) == 9  # (the camera orbits: no two frames alike)
    assert render(tmp_path, "again", threads=2) == whole


def test_one_thread_gives_the_same_bytes_as_two(whole, tmp_path):
    assert render(tmp_path, "one", threads=1) == whole


def test_chunks_give_the_frames_of_the_whole_run(whole, tmp_path):
    first = render(tmp_path, "a", threads=2, frames="0:4")
    second = render(tmp_path, "b", threads=2, frames="4:9")
    frames = list(first.values()) + list(second.values())
    assert frames == list(whole.values())

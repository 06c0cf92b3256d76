"""A short, deterministic slice of the fuzz suite (tests/fuzzing.py): every loader and the scene
parser, mutated inputs, only oslecs's own errors, in time, within memory. The long run is
``bash run.sh fuzz`` (benchmarks/fuzz.py); the inputs it found are kept below as regressions."""

import pytest
from hypothesis import HealthCheck, Phase, given, settings

from tests.fuzzing import SUFFIX, TARGETS, check, inputs, warm_up

EXAMPLES = 150


@pytest.mark.parametrize("target", TARGETS)
def test_mutated_inputs_get_an_oslecs_error_or_load(tmp_path, target):
    path = tmp_path / f"input{SUFFIX[target]}"
    warm_up(target, path)

    @settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
              phases=[Phase.generate, Phase.shrink], suppress_health_check=list(HealthCheck))
    @given(inputs(target))
    def run(data):
        check(target, data, path)

    run()


# Inputs the fuzz runs found, each once an internal error (kept as found, minimised by hypothesis).
FOUND = [
    ("scene_run", None),  # 244 characters in 8 x 6 m at 0.8 m spacing took 5 s to place (see _found_scene_run)
    ("bvh", None),  # "CHANNELS \u00b33": str.isdigit() takes a superscript three, int() does not (see _found_bvh)
    ("md5anim", None),  # frameRate 1e-320: the times overflowed (see _found_md5anim)
    ("md5anim", b"3.4e38"),  # a baseframe position of 3.4e38: the bone mesh's lengths became inf
    ("glb", None),  # a signalling nan among the weights: numpy warned while casting (see _found_glb)
    ("scene", b'"models" = {"p" = {"path" = true}}\n"crowd" = [{"model" = "p", "count" = 2, "clip" = "walk"}]\n'
              b'"output" = {"path" = "out.mp4", "resolution" = [1000000000000, 48], "duration" = 1e+308}\n'),
]


def _found_md5anim(change):
    from tests.test_formats_md5 import ANIM

    if change is None:
        return ANIM.replace("frameRate 24", "frameRate 1e-320").encode()
    return ANIM.replace("( 0 0 0 ) ( 0 0 0 )", f"( 0 0 {change.decode()} ) ( 0 0 0 )", 1).encode()


def _found_scene_run():
    from tests.test_determinism import SCENE

    return SCENE.replace("count = 24\n", "count = 244\n").encode()


def _found_bvh():
    from tests.fuzzing import seeds

    return seeds("bvh")[0].replace(b"CHANNELS 3", "CHANNELS \u00b33".encode(), 1)


def _found_glb(tmp_path):
    import numpy as np

    from tests.test_formats_gltf import Builder, _skinned_leg

    b = Builder()
    _skinned_leg(b)
    weights = b.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    view = b.doc["bufferViews"][b.doc["accessors"][weights]["bufferView"]]
    b.bin[view["byteOffset"]:view["byteOffset"] + 4] = np.array([0x7F800001], "<u4").tobytes()  # sNaN
    return b.write(tmp_path).read_bytes()


@pytest.mark.parametrize("target, data", FOUND)
def test_found_inputs_stay_fixed(tmp_path, target, data):
    if target == "md5anim":
        data = _found_md5anim(data)
    if target == "glb":
        data = _found_glb(tmp_path)
    if target == "bvh":
        data = _found_bvh()
    if target == "scene_run":
        data = _found_scene_run()
        warm_up(target, tmp_path / "warm.toml")  # (the first build loads the kernels)
    outcome = check(target, data, tmp_path / f"input{SUFFIX[target]}")["outcome"]
    assert outcome == "ok" if target == "scene_run" else outcome != "ok"  # (a valid scene, in time)

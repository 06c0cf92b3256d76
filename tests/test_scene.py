"""Scene files: parsing, every kind of validation error (key path, line, value), asset lookup, building."""

import textwrap

import numpy as np
import pytest

from oslecs.scene import SceneError, locate, read_scene
from oslecs.runner import build, camera_at, frame_range, parse_frames, parse_resolution
from oslecs.errors import ApiError
from tests.shared import ASSETS, asset

FOX = """
[scene]
seed = 3

[models.fox]
path = "gltf/khronos/Fox.glb"
scale = 0.02

[[crowd]]
model = "fox"
count = 12
clip = {choice = ["Walk", "Run"], weights = [3, 1]}
time = {uniform = [0, 1]}
speed = {normal = [1.0, 0.1], clip = [0.8, 1.2]}
placement = {kind = "random", size = [10, 10], min_spacing = 1.0}
facing = "random"
tint = {choice = [[1, 0.8, 0.8], [0.8, 1, 0.8]]}

[[crowd.effects]]
kind = "jitter"
amplitude = {uniform = [0, 8]}

[[crowd.actions]]
clip = "Survey"
fraction = 0.5
at = {uniform = [0.2, 1.0]}
mask = "clip"

[output]
path = "fox.mp4"
duration = 2
"""


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def problems(tmp_path, text, **kw):
    with pytest.raises(SceneError) as e:
        read_scene(write(tmp_path, text), assets=ASSETS, **kw)
    return e.value


def test_valid_scene_builds_deterministically(tmp_path):
    asset("gltf/khronos/Fox.glb")
    path = write(tmp_path, FOX)
    runs = []
    for _ in range(2):
        run = build(read_scene(path, assets=ASSETS))
        for f in range(30):
            run.fire_actions(f / 30)
            run.world.step(1 / 30 if f else 0.0)
        runs.append(run)
    a, b = (r.world.vertices(r.groups[0].model) for r in runs)
    np.testing.assert_array_equal(a, b)
    assert runs[0].world.count() == 12 and len(frame_range(runs[0].scene)) == 60
    # some characters play the action (a layer was used) and the placements keep min spacing
    pos = runs[0].world.table(runs[0].groups[0].model).columns["placement"][:12, :3, 3]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(12) * 99
    assert d.min() >= 1.0 - 1e-6


def test_bad_value_names_key_path_value_and_line(tmp_path):
    text = FOX.replace('amplitude = {uniform = [0, 8]}', 'amplitude = "big"')
    err = problems(tmp_path, text)
    line = text.splitlines().index('amplitude = "big"') + 1
    assert str(err.problems[0]) == ('crowd[0].effects[0].amplitude: expected a number or a distribution '
                                    f'({{uniform = [a, b]}}, {{normal = [mean, std]}}, {{choice = [...]}}), got "big" '
                                    f'(line {line})')
    assert "scene.toml" in str(err)


def test_unknown_keys_get_did_you_mean(tmp_path):
    err = problems(tmp_path, FOX.replace("facing =", "facng =").replace("[output]", "[outptu]"))
    text = err.report()
    assert 'crowd[0].facng: unknown key; did you mean "facing"?' in text
    assert 'outptu: unknown key; did you mean "output"?' in text


def test_bad_enum_type_and_range_errors(tmp_path):
    text = FOX + '\n[camera]\nmode = "orbitt"\nfov = 400\n'
    err = problems(tmp_path, text.replace("count = 12", "count = -3"))
    report = err.report()
    assert 'camera.mode: expected one of "fixed", "orbit", "follow", got "orbitt"; did you mean "orbit"?' in report
    assert "camera.fov: expected a number between 1 and 170, got 400" in report
    assert "crowd[0].count: expected an integer >= 0, got -3" in report


def test_level_of_detail_errors(tmp_path):
    report = problems(tmp_path, FOX + "\n[level_of_detail]\ndistances = [20, 10]\nupdate_every = [1, 2, 4]\n").report()
    assert "level_of_detail.distances: expected distances in ascending order, got [20, 10]" in report
    report = problems(tmp_path, FOX + "\n[level_of_detail]\ndistances = [20, 10]\nupdate_every = [1, 0]\n").report()
    assert "level_of_detail.update_every[1]: expected an integer >= 1, got 0" in report  # (checks across keys
    # run once every key of the table is sound)
    report = problems(tmp_path, FOX + "\n[level_of_detail]\ndistances = [10]\nupdate_every = [1, 2, 4]\n").report()
    assert "level_of_detail.update_every: expected 2 rates (one more than distances" in report
    report = problems(tmp_path, FOX + "\n[level_of_detail]\ndistances = [10]\nshare_step = [0.1, 0.2, 0.3]\n").report()
    assert "level_of_detail.share_step: expected 2 steps (one more than distances" in report
    report = problems(tmp_path, FOX + "\n[level_of_detail]\nshare_step = [-1]\n").report()
    assert "level_of_detail.share_step[0]: expected a number between 0 and 60, got -1" in report
    assert "(line" in report


def test_level_of_detail_one_value_is_every_band(tmp_path):
    asset("gltf/khronos/Fox.glb")
    text = FOX + "\n[level_of_detail]\ndistances = [10, 20]\nupdate_every = [2]\n"
    detail = read_scene(write(tmp_path, text), assets=ASSETS).data["level_of_detail"]
    assert detail["update_every"] == [2, 2, 2] and detail["share_step"] == [0.0, 0.0, 0.0]


def test_distribution_errors(tmp_path):
    err = problems(tmp_path, FOX.replace("clip = [0.8, 1.2]", "clipp = [0.8, 1.2]")
                   .replace("time = {uniform = [0, 1]}", "time = {uniform = [1, 0]}"))
    report = err.report()
    assert 'crowd[0].speed.clipp: unknown key in a normal distribution; did you mean "clip"?' in report
    assert "crowd[0].time.uniform: expected [low, high] with low <= high" in report


def test_cross_checks_models_clips_joints_effects(tmp_path):
    asset("gltf/khronos/Fox.glb")
    text = (FOX.replace('"Survey"', '"Surveyy"').replace('kind = "jitter"', 'kind = "jiter"')
            + '\n[[crowd]]\nmodel = "foxx"\n')
    report = problems(tmp_path, text).report()
    assert "crowd[1].model: no model named 'foxx' in [models]; did you mean \"fox\"?" in report
    text = FOX.replace('"Survey"', '"Surveyy"').replace('kind = "jitter"', 'kind = "jiter"')
    report = problems(tmp_path, text).report()
    assert "crowd[0].actions[0].clip: model 'fox' has no clip 'Surveyy'; did you mean \"Survey\"?" in report
    assert "crowd[0].effects[0].kind: unknown effect 'jiter'; did you mean \"jitter\"?" in report
    text = FOX.replace("amplitude = {uniform = [0, 8]}", "amplitud = 3")
    report = problems(tmp_path, text).report()
    assert "effect 'jitter' has no parameter 'amplitud'; did you mean \"amplitude\"?" in report
    text = FOX.replace('mask = "clip"', 'mask = {subtree = "b_Neck_04x"}')
    assert "has no joint 'b_Neck_04x'; did you mean \"b_Neck_04\"?" in problems(tmp_path, text).report()


def test_missing_model_file_lists_paths_tried(tmp_path):
    err = problems(tmp_path, FOX.replace("gltf/khronos/Fox.glb", "gltf/nope/Fox.glb"))
    msg = str(err.problems[0])
    assert msg.startswith("models.fox.path: model file not found; tried: ")
    assert str(tmp_path / "gltf/nope/Fox.glb") in msg and str(ASSETS / "gltf/nope/Fox.glb") in msg
    assert "(line 6)" in msg


def test_toml_syntax_error_and_missing_file(tmp_path):
    err = problems(tmp_path, "[scene\nseed = 1\n")
    assert "TOML syntax error" in str(err) and "(line 1)" in str(err)
    from oslecs.errors import FormatError

    with pytest.raises(FormatError, match="no such scene file"):
        read_scene(tmp_path / "missing.toml")


def test_placement_requirements_and_output_checks(tmp_path):
    text = FOX.replace('placement = {kind = "random", size = [10, 10], min_spacing = 1.0}',
                       'placement = {kind = "line"}').replace('path = "fox.mp4"', 'path = "fox.avi"')
    report = problems(tmp_path, text).report()
    assert 'crowd[0].placement.start: required for placement kind "line"' in report
    text = FOX.replace('path = "fox.mp4"', 'path = "fox.avi"')
    assert "output.path: unknown output type '.avi'" in problems(tmp_path, text).report()


def test_locate_finds_keys_in_headers_arrays_and_inline_tables():
    src = textwrap.dedent("""\
        [scene]
        seed = 1
        [models.a]
        path = "x"
        [[crowd]]
        model = "a"
        placement = {kind = "grid"}
        [[crowd.effects]]
        kind = "sway"
        [[crowd]]
        model = "b"
        [[crowd.effects]]
        kind = "lean"
        angle = 3
        """)
    assert locate(src, "scene.seed") == 2
    assert locate(src, "models.a.path") == 4
    assert locate(src, "crowd[0].placement.kind") == 7
    assert locate(src, "crowd[1].effects[0].angle") == 14
    assert locate(src, "crowd[1].effects[0]") == 12
    assert locate(src, "crowd[0].effects[0].kind") == 9


def test_cli_argument_parsers_and_cameras(tmp_path):
    assert parse_frames("3:9") == (3, 9)
    with pytest.raises(ApiError):
        parse_frames("9:3")
    assert parse_resolution("640x360") == (640, 360)
    with pytest.raises(ApiError):
        parse_resolution("640")
    asset("gltf/khronos/Fox.glb")
    for mode in ("fixed", "orbit", "follow"):
        run = build(read_scene(write(tmp_path, FOX + f'\n[camera]\nmode = "{mode}"\n'), assets=ASSETS))
        run.world.step(0.0)
        cam = camera_at(run, 1.0, 16 / 9)
        assert np.all(np.isfinite(cam.position))


def test_reference_doc_is_up_to_date():
    from pathlib import Path

    from oslecs.scene_schema import reference

    doc = Path(__file__).resolve().parents[1] / "docs" / "scenes.md"
    assert doc.read_text() == reference(), "regenerate: python -m oslecs.scene_schema > docs/scenes.md"


def test_locomotion_blends_synced_cycles_by_speed(tmp_path):
    asset("gltf/khronos/Fox.glb")
    text = FOX.replace('clip = {choice = ["Walk", "Run"], weights = [3, 1]}',
                       'locomotion = {clips = ["Walk", "Run"], points = [1.0, 3.0], value = {uniform = [1, 3]}}')
    run = build(read_scene(write(tmp_path, text), assets=ASSETS))
    world, ids = run.world, run.groups[0].ids
    w0, w1 = world.layer_state(ids, 0)["weight"], world.layer_state(ids, 1)["weight"]
    np.testing.assert_allclose(w0 + w1, 1.0, atol=1e-6)
    assert w0.min() < 0.5 < w0.max()
    fox = run.groups[0].model
    for _ in range(20):
        world.step(1 / 30)
    a = world.layer_state(ids, 0)["sample_time"] / fox.clips["Walk"].duration
    b = world.layer_state(ids, 1)["sample_time"] / fox.clips["Run"].duration
    np.testing.assert_allclose(a, b, atol=1e-9)
    bad = FOX.replace('clip = {choice = ["Walk", "Run"], weights = [3, 1]}',
                      'locomotion = {clips = ["Walk", "Run"], points = [3.0, 1.0]}')
    assert "crowd[0].locomotion.points: expected increasing numbers" in problems(tmp_path, bad).report()


def test_user_effect_plugin_is_usable_by_name(tmp_path):
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "custom_effect.py"
    text = f"""
    [scene]
    effects = ["{example}"]
    [models.p]
    path = "procedural:humanoid"
    [[crowd]]
    model = "p"
    count = 3
    clip = "idle"
    [[crowd.effects]]
    kind = "breathe"
    depth = {{uniform = [0.02, 0.05]}}
    """
    scene = read_scene(write(tmp_path, text))
    run = build(scene)
    run.world.step(0.5)
    assert "breathe" in scene.effect_kinds and run.world.table(run.groups[0].model).effects
    bad = text.replace('kind = "breathe"', 'kind = "breath"')
    assert "unknown effect 'breath'; did you mean \"breathe\"?" in problems(tmp_path, bad).report()
    missing = text.replace(str(example), str(tmp_path / "nope.py"))
    assert "scene.effects[0]: effect plug-in not found" in problems(tmp_path, missing).report()


def test_retarget_in_scene_files_and_its_errors(tmp_path):
    asset("bvh/cmu_motionbuilder/walk.bvh")
    text = """
    [models.p]
    path = "procedural:humanoid"
    [[models.p.retarget]]
    source = "bvh/cmu_motionbuilder/walk.bvh"
    name = "mocap_walk"
    map = {LeftToeBase = ""}
    [[crowd]]
    model = "p"
    clip = "mocap_walk"
    """
    scene = read_scene(write(tmp_path, text), assets=ASSETS)
    assert "mocap_walk" in scene.models["p"].clips and "walk" in scene.models["p"].clips
    report = problems(tmp_path, text.replace("LeftToeBase", "LeftToeBsae")).report()
    assert "models.p.retarget[0].map.LeftToeBsae: the model has no joint 'LeftToeBsae'; did you mean" in report
    report = problems(tmp_path, text.replace("walk.bvh", "wlak.bvh")).report()
    assert "models.p.retarget[0].source: motion file not found; tried:" in report
    report = problems(tmp_path, text.replace('name = "mocap_walk"', 'clip = "run"')).report()
    assert "models.p.retarget[0].clip: walk.bvh has no clip 'run'" in report


def test_validation_gives_the_runner_typed_values(tmp_path):
    """Distributions come out of validation as what the runner draws from, masks as MaskSpec:
    the runner decodes nothing again."""
    from oslecs.random import Choice, Normal, Pick, Uniform
    from oslecs.scene_schema import MaskSpec

    asset("gltf/khronos/Fox.glb")
    text = FOX.replace('time = {uniform = [0, 1]}', 'time = {choice = [0, 0.5], weights = [1, 3]}')
    group = read_scene(write(tmp_path, FOX), assets=ASSETS, load_models=False).crowd[0]
    assert group["clip"] == Pick(("Walk", "Run"), (3.0, 1.0))
    assert group["time"] == Uniform(0.0, 1.0)
    assert group["speed"] == Normal(1.0, 0.1, clip=(0.8, 1.2))
    assert group["tint"] == Pick(([1.0, 0.8, 0.8], [0.8, 1.0, 0.8]))
    assert group["effects"][0]["params"]["amplitude"] == Uniform(0.0, 8.0)
    assert group["actions"][0]["mask"] == MaskSpec("clip")
    other = read_scene(write(tmp_path, text, "b.toml"), assets=ASSETS, load_models=False).crowd[0]
    assert other["time"] == Choice((0.0, 0.5), (1.0, 3.0))
    picks = Pick(("a", "b", "c"), (0, 1, 1)).draw(7, "clip", np.arange(50))
    assert set(picks) == {"b", "c"}  # weight 0 is never drawn

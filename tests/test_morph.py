"""Morph targets (oslecs.morph, systems.morph): weights from clips blended like joint tracks (layers,
masks, override, additive), per-character overrides, morph-then-skin against a dense numpy
reference (linear blend, dual quaternions, mesh levels), the weights of every shared morph file
against three.js's, and the loader's errors."""

import dataclasses
import warnings

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, World
from oslecs.masks import JointMask
from oslecs.model import CUBICSPLINE, LINEAR, STEP, with_skinning
from oslecs.morph import MorphTargets, MorphTrack, morph_names
from tests.npref import forward_kinematics, morph_weights, morphed, skin, skin_dq
from tests.shared import asset, reference, reference_files
from tests.synth import random_model


def _morph_model(seed=0, channels=3, interpolation=LINEAR, defaults=None, joints=6):
    """A random skinned model with ``channels`` morph targets (each moving a random third of the
    vertices) on joint 1's subtree, and clips c0 and c1 animating all of them."""
    rng = np.random.default_rng(seed)
    base = random_model(seed, joints=joints, vertices=60, influences=3)
    v = base.mesh.num_vertices
    vertices, positions, normals, offsets = [], [], [], [0]
    for _ in range(channels):
        moved = np.sort(rng.choice(v, v // 3, replace=False))
        vertices.append(moved)
        positions.append(rng.normal(size=(len(moved), 3)))
        normals.append(rng.normal(size=(len(moved), 3)) * 0.3)
        offsets.append(offsets[-1] + len(moved))
    morphs = MorphTargets(names=tuple(f"m{k}" for k in range(channels)),
                          defaults=np.zeros(channels) if defaults is None else defaults,
                          joints=np.full(channels, 1), offsets=offsets, vertices=np.concatenate(vertices),
                          positions=np.concatenate(positions), normals=np.concatenate(normals))
    clips = {}
    for name, clip in base.clips.items():
        times = np.sort(rng.uniform(0, clip.duration, 4))
        per_key = 3 if interpolation == CUBICSPLINE else 1
        track = MorphTrack(channels=np.arange(channels), times=times,
                           values=rng.uniform(-0.5, 1.5, (per_key * 4, channels)), interpolation=interpolation)
        clips[name] = dataclasses.replace(clip, morph=(track,))
    return dataclasses.replace(base, mesh=dataclasses.replace(base.mesh, morphs=morphs), clips=clips)


def _numpy_mesh(model, world_matrices, weights, dual=False):
    mesh = morphed(model.mesh, weights)
    return (skin_dq if dual else skin)(mesh, world_matrices.astype(float))


@pytest.mark.parametrize("interpolation", [STEP, LINEAR, CUBICSPLINE])
@pytest.mark.parametrize("dual", [False, True], ids=["linear", "dual_quaternion"])
def test_morph_then_skin_matches_numpy(interpolation, dual):
    model = _morph_model(3, interpolation=interpolation, defaults=np.array([0.2, 0.0, -0.1]))
    if dual:
        model = with_skinning(model, "dual_quaternion")
    n = 21  # a block and single characters
    times = np.linspace(0, model.clips["c0"].duration * 1.1, n)
    world = World()
    world.spawn(model, n, clip="c0", time=times, speed=0.0, mode="once")  # past the end: the last key
    world.step(0.0)
    got = world.morph_weights(model)
    for i in range(n):
        want = morph_weights(model, "c0", times[i] if times[i] <= model.clips["c0"].duration else
                             model.clips["c0"].duration)
        np.testing.assert_allclose(got[i], want, atol=1e-5)
        pos, nrm = _numpy_mesh(model, world.joint_world_matrices(model)[i], got[i], dual)
        np.testing.assert_allclose(world.vertices(model)[i], pos, atol=2e-4, rtol=1e-5)
        np.testing.assert_allclose(world.normals(model)[i], nrm, atol=2e-4)


def test_layers_blend_override_add_and_mask_the_weights():
    model = _morph_model(5, defaults=np.array([0.3, 0.0, 0.0]))
    world = World(layers=3)
    ids = world.spawn(model, 4, clip="c0", time=0.4, speed=0.0)
    a, b = morph_weights(model, "c0", 0.4), morph_weights(model, "c1", 0.7)
    world.set_layer(ids, 1, clip="c1", time=0.7, speed=0.0, weight=3.0, blend="blend")
    world.step(0.0)
    np.testing.assert_allclose(world.morph_weights(model)[0], (a + 3 * b) / 4, atol=1e-5)  # normalised blend
    world.set_layer(ids, 1, blend="override", weight=0.25)
    world.step(0.0)
    np.testing.assert_allclose(world.morph_weights(model)[0], a + 0.25 * (b - a), atol=1e-5)
    world.set_layer(ids, 1, blend="additive", weight=0.5)
    world.step(0.0)
    ref = morph_weights(model, "c1", 0.0)  # the clip's first frame: the default reference
    np.testing.assert_allclose(world.morph_weights(model)[0], a + 0.5 * (b - ref), atol=1e-5)
    # a mask applies to a channel through its mesh's joint (joint 1 here)
    world.set_layer(ids[:2], 1, blend="override", weight=1.0, mask=JointMask.joints(model.skeleton, [1], 0.0))
    world.set_layer(ids[2:], 1, blend="override", weight=1.0, mask=JointMask.joints(model.skeleton, [1], 1.0))
    world.step(0.0)
    np.testing.assert_allclose(world.morph_weights(model)[0], a, atol=1e-5)
    np.testing.assert_allclose(world.morph_weights(model)[3], b, atol=1e-5)
    # no clip at all: the defaults
    world.set_layer(ids, 0, clip=None)
    world.set_layer(ids, 1, clip=None)
    world.step(0.0)
    np.testing.assert_allclose(world.morph_weights(model), np.tile(model.mesh.morphs.defaults, (4, 1)))


def test_per_character_overrides_and_their_errors():
    model = _morph_model(7)
    world = World()
    ids = world.spawn(model, 5, clip="c0", time=0.3, speed=0.0)
    world.set_morph_weights(ids[1:3], {"m1": [0.9, -0.4]})
    world.set_morph_weights(ids[4:], {"m0": 2, "m2": 0.5})
    world.step(0.0)
    w = world.morph_weights(model)
    clips = morph_weights(model, "c0", 0.3)
    np.testing.assert_allclose(w[0], clips, atol=1e-5)
    np.testing.assert_allclose(w[1], [clips[0], 0.9, clips[2]], atol=1e-5)
    np.testing.assert_allclose(w[2], [clips[0], -0.4, clips[2]], atol=1e-5)
    np.testing.assert_allclose(w[4], [2.0, clips[1], 0.5], atol=1e-5)
    pos, _ = _numpy_mesh(model, world.joint_world_matrices(model)[4], w[4])
    np.testing.assert_allclose(world.vertices(model)[4], pos, atol=2e-4, rtol=1e-5)
    world.set_morph_weights(ids[4:], {"m0": np.nan})  # back to the clip for that channel
    world.set_morph_weights(ids[1:2], None)  # every channel back
    world.step(0.0)
    w = world.morph_weights(model)
    np.testing.assert_allclose(w[4], [clips[0], clips[1], 0.5], atol=1e-5)
    np.testing.assert_allclose(w[1], clips, atol=1e-5)
    with pytest.raises(ApiError, match="has no morph target 'smile'; its morph targets: 'm0', 'm1', 'm2'"):
        world.set_morph_weights(ids, {"smile": 1.0})
    for bad in (np.inf, "x", [1.0, 2.0], 1e4, True):
        with pytest.raises(ApiError, match="'m0': expected a number"):
            world.set_morph_weights(ids, {"m0": bad})
    with pytest.raises(ApiError, match="expected a mapping"):
        world.set_morph_weights(ids, [1.0, 2.0, 3.0])
    plain = random_model(1)
    world.spawn(plain, 1)
    with pytest.raises(ApiError, match=r"its morph targets: \(none\)"):
        world.set_morph_weights(world.spawn(plain, 1), {"m0": 1.0})


def test_mesh_levels_carry_the_morph_targets(tmp_path, monkeypatch):
    from oslecs.humanoid import humanoid
    from oslecs.lod import with_mesh_levels

    monkeypatch.setenv("OSLECS_CACHE_DIR", str(tmp_path / "cache"))
    base = humanoid()
    rng = np.random.default_rng(2)
    moved = np.sort(rng.choice(base.mesh.num_vertices, 400, replace=False))
    morphs = MorphTargets(names=("bulge",), defaults=[0.0], joints=[0], offsets=[0, 400], vertices=moved,
                          positions=rng.normal(size=(400, 3)) * 0.02, normals=np.zeros((400, 3)))
    model = with_mesh_levels(dataclasses.replace(base, mesh=dataclasses.replace(base.mesh, morphs=morphs)), 2)
    world = World()
    ids = world.spawn(model, 3, clip="walk", time=0.2)
    world.set_mesh_level(ids, [0, 1, 2])
    world.set_morph_weights(ids, {"bulge": 0.8})
    world.step(0.1)
    for i, k in enumerate([0, 1, 2]):
        mesh = model.mesh if k == 0 else model.levels[k - 1].mesh
        assert mesh.morphs is not None
        level = dataclasses.replace(model, mesh=mesh)
        pos, nrm = _numpy_mesh(level, world.joint_world_matrices(model)[i], [0.8])
        np.testing.assert_allclose(world.level_vertices(model, k)[i], pos, atol=2e-4, rtol=1e-5)
        if k:  # a level's vertex is its source vertex of the full mesh, morphed the same
            src = model.levels[k - 1].source
            full, _ = _numpy_mesh(model, world.joint_world_matrices(model)[i], [0.8])
            np.testing.assert_allclose(pos, full[src], atol=1e-6)


def test_instanced_followers_with_their_own_weights_are_skinned():
    model = _morph_model(9)
    world = World()
    ids = world.spawn(model, 6, clip="c0", time=0.5, speed=0.0)
    world.set_pose_sharing(ids, 0.5)
    world.set_instanced_sharing(True)
    world.set_morph_weights(ids[3:], {"m2": 1.0})
    world.step(0.0)
    w = world.morph_weights(model)
    inst = world.table(model).instanced
    assert inst is not None and len(inst[1])  # some followers drawn as their leader's mesh
    for f, lead in zip(inst[1], inst[2]):
        np.testing.assert_array_equal(w[f], w[lead])  # ... only with the leader's weights
    for i in sorted(set(range(6)) - set(inst[1].tolist())):
        pos, _ = _numpy_mesh(model, world.joint_world_matrices(model)[i], w[i])
        np.testing.assert_allclose(world.vertices(model)[i], pos, atol=2e-4, rtol=1e-5)
    assert set(range(3, 6)) - set(inst[1].tolist())  # the ones with their own face are skinned


def test_tracks_and_targets_refuse_bad_data():
    with pytest.raises(ValueError, match="strictly increasing"):
        MorphTrack(channels=[0], times=[0.0, 0.0], values=[[0.0], [1.0]])
    with pytest.raises(ValueError, match="finite"):
        MorphTrack(channels=[0], times=[0.0], values=[[np.nan]])
    with pytest.raises(ValueError, match="not unique"):
        MorphTargets(names=("a", "a"), defaults=[0, 0], joints=[0, 0], offsets=[0, 0, 0], vertices=[],
                     positions=np.zeros((0, 3)), normals=np.zeros((0, 3)))
    targets = MorphTargets(names=("a",), defaults=[0], joints=[0], offsets=[0, 1], vertices=[99],
                           positions=np.zeros((1, 3)), normals=np.zeros((1, 3)))
    mesh = random_model(0).mesh
    with pytest.raises(ValueError, match="moves vertex 99"):
        dataclasses.replace(mesh, morphs=targets)


@pytest.mark.parametrize("relpath", reference_files("gltf", morph=True))
def test_weights_match_three_at_every_sample(relpath):
    """World's morph weights against three.js's ``morph_weights`` (per primitive; a mesh's
    primitives share one vector) at rest and every sample of the reference."""
    ref = reference(relpath)
    model = oslecs.load(asset(relpath))
    sources = list(model.metadata["primitive_sources"])
    names = morph_names(model)
    states = [(None, 0.0, ref["rest"])] + [(a["three_name"], s["t"], s) for a in ref["animations"]
                                           for s in a["samples"]]
    channel_of = {}
    for p in ref["primitives"]:
        if p["morph_targets"]:
            node_names = [n for n in names if n.split("/")[0] in (p["node_name"] or f"node_{p['node']}", )]
            channel_of[sources.index((p["node"], p["mesh"], p["primitive"]))] = \
                [names.index(n) for n in node_names] if len(node_names) == p["morph_targets"] else \
                list(range(p["morph_targets"]))
    for clip, t, state in states:
        world = World()
        world.spawn(model, 1, clip=clip, time=t, speed=0.0, mode="once")
        got = world.morph_weights(model)[0]
        for k, (p, want) in enumerate(zip(ref["primitives"], state["morph_weights"])):
            if want is None:
                continue
            ours = got[channel_of[sources.index((p["node"], p["mesh"], p["primitive"]))]]
            np.testing.assert_allclose(ours, want, atol=1e-6, err_msg=f"{relpath} {clip} t={t} primitive {k}")


def test_loader_names_defaults_and_pinpoint_errors(tmp_path):
    simple = oslecs.load(asset("gltf/khronos/SimpleMorph/SimpleMorph.gltf"))
    assert morph_names(simple) == ("0", "1")
    np.testing.assert_allclose(simple.mesh.morphs.defaults, [0.5, 0.5])
    stress = oslecs.load(asset("gltf/khronos/MorphStressTest/MorphStressTest.gltf"))
    assert len(morph_names(stress)) == 8 and len(stress.mesh.primitives) == 2  # two primitives, one weight vector
    assert stress.mesh.morphs.touched().size < stress.mesh.num_vertices  # sparse: only the moved vertices
    import json
    import shutil

    folder = tmp_path / "m"
    shutil.copytree(asset("gltf/khronos/SimpleMorph/SimpleMorph.gltf").parent, folder)
    path = folder / "SimpleMorph.gltf"
    doc = json.loads(path.read_text())
    doc["meshes"][0]["weights"] = [0.5]
    path.write_text(json.dumps(doc))
    with pytest.raises(oslecs.FormatError, match=r"meshes\[0\]\.weights.*expected 2 finite numbers"):
        oslecs.load(path)
    doc["meshes"][0]["weights"] = [0.5, 0.5]
    doc["meshes"][0]["primitives"][0]["targets"][1]["POSITION"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(oslecs.FormatError, match=r"targets\[1\]\.POSITION"):
        oslecs.load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        oslecs.load(asset("gltf/khronos/SimpleMorph/SimpleMorph.gltf"))


def test_skinned_rest_pose_with_default_weights_equals_numpy():
    model = _morph_model(11, defaults=np.array([0.5, -0.25, 1.0]))
    world = World()
    world.spawn(model, 2)
    world.step(0.0)
    t, q, s = model.skeleton.rest_translation, model.skeleton.rest_rotation, model.skeleton.rest_scale
    fk = forward_kinematics(model.skeleton.parents, t.astype(float), q.astype(float), s.astype(float))
    pos, _ = _numpy_mesh(model, fk, model.mesh.morphs.defaults)
    np.testing.assert_allclose(world.vertices(model)[1], pos, atol=2e-4, rtol=1e-5)


def test_scene_key_varies_the_weights_per_character_seeded(tmp_path):
    from oslecs.runner import build
    from tests.test_scene import problems, read_scene, write

    asset("gltf/threejs_morph/Horse.glb")
    text = """
    [models.h]
    path = "gltf/threejs_morph/Horse.glb"
    scale = 0.01
    [[crowd]]
    model = "h"
    count = 6
    clip = "horse_A_"
    morph = {horse_A_003 = {uniform = [0.2, 0.9]}, horse_A_007 = 0.5}
    """
    from tests.shared import ASSETS

    runs = []
    for _ in range(2):
        run = build(read_scene(write(tmp_path, text), assets=ASSETS))
        run.world.step(0.0)
        runs.append(run.world.morph_weights(run.groups[0].model).copy())
    np.testing.assert_array_equal(runs[0], runs[1])  # seeded
    names = morph_names(run.groups[0].model)
    w3, w7 = runs[0][:, names.index("horse_A_003")], runs[0][:, names.index("horse_A_007")]
    assert np.all((w3 >= 0.2) & (w3 <= 0.9)) and np.ptp(w3) > 0.05 and np.all(w7 == 0.5)
    report = problems(tmp_path, text.replace("horse_A_007 = 0.5", "horse_A_0077 = 0.5")).report()
    assert "crowd[0].morph.horse_A_0077: model 'h' has no morph target 'horse_A_0077'; did you mean" in report
    report = problems(tmp_path, text.replace("horse_A_007 = 0.5", 'horse_A_007 = "x"')).report()
    assert "crowd[0].morph.horse_A_007" in report

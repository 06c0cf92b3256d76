"""oslecs.attachments and oslecs.props: props follow their joint every frame (after post-effects, in
parent-before-prop order), vectorised, animated props, props on props, despawn, errors, mesh-file
and procedural props, and the [[crowd.attachments]] scene key."""

import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh

import oslecs
from oslecs import ApiError, FormatError, World
from oslecs.props import PROCEDURAL_PROPS, box, lantern, procedural_prop, prop_from_mesh, sphere
from oslecs.runner import attachment_offset, build
from oslecs.scene import SceneError, read_scene
from oslecs.transforms import compose_trs
from tests.shared import ASSETS, asset
from tests.synth import random_quats

ROOT = Path(__file__).resolve().parents[1]
DT = 1 / 30


@pytest.fixture(scope="module")
def person():
    return oslecs.humanoid()


def offset(t=(0.0, 0.0, 0.0), seed=None):
    """A translation, or a random rigid transform with a scale when ``seed`` is given."""
    if seed is None:
        out = np.eye(4)
        out[:3, 3] = t
        return out
    rng = np.random.default_rng(seed)
    return compose_trs(rng.normal(size=3) * 0.2, random_quats(rng, 1)[0], np.full(3, rng.uniform(0.5, 2)))


def joint_world(world, model, parents, joint):
    rows = world.rows(parents)
    return world.joint_world_matrices(model)[rows, model.skeleton.index(joint)].astype(np.float64)


def placed(world, model, props):
    return world.placements(model)[world.rows(props)].astype(np.float64)


def posed_vertices(model, placement):
    """Bind positions of a rigid one-joint prop under each placement ``(n, 4, 4)``: ``(n, V, 3)``."""
    p = model.mesh.positions.astype(np.float64)
    return np.einsum("nij,vj->nvi", placement[:, :3, :3], p) + placement[:, None, :3, 3]


def walkers(world, model, n, seed=0):
    """``n`` walkers at random places and headings, with their own clip times and speeds."""
    rng = np.random.default_rng(seed)
    half = rng.uniform(-np.pi, np.pi, n) / 2
    heading = np.stack([np.zeros(n), np.sin(half), np.zeros(n), np.cos(half)], axis=1)
    place = compose_trs(rng.uniform(-3, 3, (n, 3)) * [1, 0, 1], heading, np.ones((n, 3)))
    return world.spawn(model, n, clip="walk", time=rng.uniform(0, 1, n), speed=rng.uniform(0.8, 1.2, n),
                       placement=place)


# -- following the joint -----------------------------------------------------------------------

def test_prop_follows_its_joint_after_post_effects_when_its_table_comes_first(person):
    hat_model, saw_model = sphere(), box()
    world = World()
    hats = world.spawn(hat_model, 4)  # the props' tables exist before the parents'
    saws = world.spawn(saw_model, 4)
    ids = walkers(world, person, 4)
    world.add_effect(ids, "look_at", target=[0, 1.6, 5], limit=60)  # post-effect on Head, above HeadTop_End
    world.add_effect(ids, "look_at", ["Spine2"], target=[3, 1.0, 0], limit=40)  # above RightHand
    assert [m.name for m in world.models][:2] == ["sphere", "box"]
    hat_off, saw_off = offset((0, 0.1, 0)), offset(seed=3)
    world.attach(hats, ids, "HeadTop_End", hat_off)
    world.attach(saws, ids, "RightHand", saw_off)
    plain = World()  # the same walkers without effects: the post-effects must matter
    plain_ids = walkers(plain, person, 4)
    moved = 0.0
    for f in range(12):
        world.step(DT)
        plain.step(DT)
        for props, model, joint, off in ((hats, hat_model, "HeadTop_End", hat_off), (saws, saw_model, "RightHand",
                                                                                      saw_off)):
            want = joint_world(world, person, ids, joint) @ off
            np.testing.assert_allclose(placed(world, model, props), want, atol=2e-6)
            # the prop's own pipeline ran after it was placed: its vertices are there this frame
            np.testing.assert_allclose(world.vertices(model)[world.rows(props)], posed_vertices(model, want),
                                       atol=2e-5)
            moved = max(moved, np.abs(joint_world(plain, person, plain_ids, joint) - joint_world(
                world, person, ids, joint)).max())
    assert moved > 0.05


def test_many_props_vectorised_with_shared_parents_and_per_prop_offsets(person):
    n_parents, per = 40, 12
    world = World()
    ids = walkers(world, person, n_parents, seed=2)
    prop_model = box()
    props = world.spawn(prop_model, n_parents * per)
    parents = np.repeat(ids, per)
    offs = np.stack([offset(seed=k) for k in range(len(props))])
    group = world.attach(props, parents, "LeftForeArm", offs)
    assert len(group) == len(props) and group.offsets.shape == (len(props), 4, 4)
    for _ in range(3):
        world.step(DT)
        want = np.einsum("nij,njk->nik", joint_world(world, person, parents, "LeftForeArm"), offs)
        np.testing.assert_allclose(placed(world, prop_model, props), want, atol=2e-6)
    np.testing.assert_array_equal(world.parent_of(props), parents)


def test_an_animated_model_can_be_a_prop(person):
    rider = oslecs.humanoid(name="rider", height=0.4)  # a small walker riding on a shoulder
    world = World()
    ids = walkers(world, person, 3, seed=4)
    riders = world.spawn(rider, 3, clip="walk", time=[0.0, 0.2, 0.4])
    off = offset((0, 0.05, 0))
    world.attach(riders, ids, "RightShoulder", off)
    foot = []
    for f in range(6):
        world.step(DT)
        place = placed(world, rider, riders)
        np.testing.assert_allclose(place, joint_world(world, person, ids, "RightShoulder") @ off, atol=2e-6)
        ref = World()  # the rider alone, placed there, at the same clip time
        ref.spawn(rider, 3, clip="walk", time=world.layer_state(riders, 0)["time"], placement=place)
        np.testing.assert_allclose(world.joint_world_matrices(rider), ref.joint_world_matrices(rider), atol=2e-5)
        foot.append(np.linalg.solve(place[0], world.joint_world_matrices(rider)[0, 17, :, 3]))
    assert np.ptp(np.array(foot)[:, 1]) > 0.005  # its left foot moves in its own frame: it is animated


def test_a_prop_on_a_prop_follows_both(person):
    world = World()
    hat_model, crate_model = sphere(radius=0.05), box()
    hats = world.spawn(hat_model, 2)  # table order: hat, crate, person; frame order: person, crate, hat
    crates = world.spawn(crate_model, 2)
    ids = walkers(world, person, 2, seed=5)
    a, b = offset((0, 0.15, 0)), offset(seed=9)
    world.attach(hats, crates, "root", b)
    world.attach(crates, ids, "HeadTop_End", a)
    assert [t.model.name for t in world._frame_order()] == ["humanoid", "box", "sphere"]
    for _ in range(5):
        world.step(DT)
        head = joint_world(world, person, ids, "HeadTop_End")
        np.testing.assert_allclose(placed(world, hat_model, hats), head @ a @ b, atol=3e-6)
        np.testing.assert_allclose(world.vertices(hat_model), posed_vertices(hat_model, head @ a @ b), atol=3e-5)


def test_attach_places_at_once_and_reattach_moves_the_prop(person):
    world = World()
    ids = walkers(world, person, 2, seed=6)
    world.step(0.3)
    prop_model, hat_model = lantern(), sphere()
    props = world.spawn(prop_model, 2)
    hat = world.spawn(hat_model, 1)
    world.attach(hat, props[0], "root", offset((0, 0.1, 0)))
    off = offset((0, -0.05, 0))
    world.attach(props, ids[0], "LeftHand", off)  # no step: reads are consistent right away
    want = joint_world(world, person, ids[:1], "LeftHand") @ off
    np.testing.assert_allclose(placed(world, prop_model, props), np.repeat(want, 2, 0), atol=2e-6)
    np.testing.assert_allclose(world.vertices(prop_model), posed_vertices(prop_model, np.repeat(want, 2, 0)),
                               atol=2e-5)
    np.testing.assert_allclose(placed(world, hat_model, hat), want @ offset((0, 0.1, 0)), atol=2e-6)
    world.attach(props[1:], ids[1], "RightHand")  # moves it; the other stays on ids[0]
    np.testing.assert_array_equal(world.parent_of(props), [ids[0], ids[1]])
    np.testing.assert_allclose(placed(world, prop_model, props[1:]), joint_world(world, person, ids[1:], "RightHand"),
                               atol=2e-6)
    world.detach(props[:1])
    before = placed(world, prop_model, props[:1])
    world.step(0.2)
    np.testing.assert_array_equal(placed(world, prop_model, props[:1]), before)  # detached: stays put
    assert world.parent_of(props).tolist() == [-1, ids[1]]


# -- despawn ---------------------------------------------------------------------------------------

def test_despawning_a_parent_detaches_its_props_where_they_are_and_rows_stay_right(person):
    world = World()
    ids = walkers(world, person, 6, seed=7)
    prop_model = box()
    props = world.spawn(prop_model, 6)
    off = offset((0.1, 0, 0))
    world.attach(props, ids, "RightHand", off)
    world.step(DT)
    left_behind = placed(world, prop_model, props[1:2])
    world.despawn(ids[1:2])  # rows of the last parents move into the hole
    world.despawn(props[3:4])
    assert world.count(prop_model) == 5
    assert world.parent_of(props[[0, 1, 2, 4, 5]]).tolist() == [ids[0], -1, ids[2], ids[4], ids[5]]
    for _ in range(4):
        world.step(DT)
        keep = np.array([0, 2, 4, 5])
        np.testing.assert_allclose(placed(world, prop_model, props[keep]),
                                   joint_world(world, person, ids[keep], "RightHand") @ off, atol=2e-6)
        np.testing.assert_array_equal(placed(world, prop_model, props[1:2]), left_behind)
    world.despawn(ids[keep])
    assert world.attachment_groups() == [] and world.count(prop_model) == 5
    world.step(DT)  # nothing left to follow: no error


# -- errors ----------------------------------------------------------------------------------------

def test_errors_name_the_problem(person):
    world = World()
    ids = walkers(world, person, 3)
    crate, hat = box(), sphere()
    crates = world.spawn(crate, 3)
    hats = world.spawn(hat, 2)
    with pytest.raises(ApiError, match=r"no joint named 'RightHnd'; did you mean \"RightHand\""):
        world.attach(crates, ids, "RightHnd")
    with pytest.raises(ApiError, match="3 props but 2 parents"):
        world.attach(crates, ids[:2], "RightHand")
    with pytest.raises(ApiError, match="one model"):
        world.attach(np.concatenate([crates[:1], hats[:1]]), ids[0], "Head")
    with pytest.raises(ApiError, match="does not exist"):
        world.attach(crates, [ids[0], ids[1], 999], "Head")
    with pytest.raises(ApiError, match="listed twice"):
        world.attach([crates[0], crates[0]], ids[0], "Head")
    with pytest.raises(ApiError, match="offset"):
        world.attach(crates, ids, "Head", np.eye(3))
    with pytest.raises(ApiError, match="affine"):
        world.attach(crates, ids, "Head", np.ones((4, 4)))
    with pytest.raises(ApiError, match="cycle"):
        world.attach(ids[:1], ids[1], "Head")  # a model carrying itself
    world.attach(crates, ids, "Head")
    world.attach(hats, crates[:2], "root")
    with pytest.raises(ApiError, match=r"'sphere' carries 'humanoid' carries 'box' carries 'sphere'.*cycle"):
        world.attach(ids[:1], hats[0], "root")  # humanoid -> box -> sphere -> humanoid
    with pytest.raises(ApiError, match="not attached"):
        world.detach(ids[:1])
    assert world.parent_of(ids).tolist() == [-1, -1, -1]  # the failed attaches changed nothing


# -- props from meshes and procedural props --------------------------------------------------------

def test_mesh_files_trimesh_reads_become_static_props(tmp_path, person):
    mesh = trimesh.creation.box(extents=(0.2, 0.4, 0.1))
    mesh.visual.vertex_colors = [200, 30, 30, 255]
    mesh.export(tmp_path / "crate.ply")
    mesh.export(tmp_path / "crate.stl")
    trimesh.creation.icosphere(subdivisions=1, radius=0.5).export(tmp_path / "ball.obj")
    ply = prop_from_mesh(tmp_path / "crate.ply", scale=2.0)
    stl = prop_from_mesh(str(tmp_path / "crate.stl"), name="crate")
    obj = prop_from_mesh(tmp_path / "ball.obj")
    assert (ply.name, stl.name, obj.name) == ("crate", "crate", "ball")
    for model, size in ((ply, [0.4, 0.8, 0.2]), (stl, [0.2, 0.4, 0.1]), (obj, None)):
        assert model.skeleton.num_joints == 1 and model.mesh.palette_joints.tolist() == [0]
        assert np.all(model.mesh.influence_weights == 1)
        if size is not None:
            np.testing.assert_allclose(np.ptp(model.mesh.positions, axis=0), size, atol=1e-6)
            assert model.mesh.num_triangles == 12
            assert model.mesh.num_vertices == 24  # split at the box's edges: flat faces
    np.testing.assert_allclose(np.linalg.norm(obj.mesh.positions, axis=1), 0.5, atol=1e-6)
    np.testing.assert_allclose(ply.mesh.colors[:, :3], np.tile([200 / 255, 30 / 255, 30 / 255], (24, 1)), atol=1e-6)
    world = World()
    ids = walkers(world, person, 1)
    p = world.spawn(ply, 1)
    world.attach(p, ids, "RightHand", offset((0, -0.2, 0)))
    world.step(DT)
    np.testing.assert_allclose(world.vertices(ply)[0], posed_vertices(ply, placed(world, ply, p))[0], atol=2e-5)
    assert prop_from_mesh(trimesh.Scene([mesh])).mesh.num_vertices == 24
    (tmp_path / "junk.stl").write_text("solid nothing\nendsolid nothing\n")
    with pytest.raises(FormatError, match="junk.stl"):
        prop_from_mesh(tmp_path / "junk.stl")
    with pytest.raises(FormatError, match="no such file"):
        prop_from_mesh(tmp_path / "missing.obj")


@pytest.mark.parametrize("name", sorted(PROCEDURAL_PROPS))
def test_procedural_props_are_one_joint_rigid_models(name):
    model = procedural_prop(name)
    mesh = model.mesh
    assert model.skeleton.names == ("root",) and model.units == "m" and model.source == f"procedural:{name}"
    assert mesh.num_triangles > 0 and np.all(mesh.influence_joints == 0) and np.all(mesh.influence_weights == 1)
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    assert all(p.material is not None and len(p.material.base_color) == 4 for p in mesh.primitives)
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    assert 0.05 < np.max(hi - lo) < 1.0  # hand-sized, in metres
    if name in ("box", "cylinder", "sphere", "capsule"):
        np.testing.assert_allclose(lo, -hi, atol=1e-6)  # centred on the origin
    if name == "lantern":
        assert hi[1] <= 0.01 and lo[1] < -0.25  # hangs below its ring
    if name == "sword":
        assert lo[1] < 0 < hi[1] and hi[1] > 0.8  # grip at the origin, blade up
    pose = oslecs.evaluate(model, None, 0.0)
    np.testing.assert_allclose(np.concatenate(pose.vertices), mesh.positions, atol=1e-6)


def test_procedural_prop_sizes_and_errors():
    np.testing.assert_allclose(np.ptp(box((1, 2, 3)).mesh.positions, axis=0), [1, 2, 3])
    np.testing.assert_allclose(np.ptp(lantern(0.6).mesh.positions, axis=0)[1], 0.6, atol=0.02)
    with pytest.raises(ApiError, match="positive"):
        box((1, -1, 1))
    with pytest.raises(ApiError, match="known: box"):
        procedural_prop("chainsaw")


# -- scenes ----------------------------------------------------------------------------------------

CARRY = """
[scene]
seed = 8

[models.person]
path = "procedural:humanoid"

[models.lamp]
path = "procedural:lantern"
scale = 1.5

[models.crate]
path = "crate.stl"
scale = 0.5
up = "+Z"

[[crowd]]
model = "person"
count = 10
clip = "walk"
travel = 1.1
time = {uniform = [0, 1]}
placement = {kind = "line", start = [-3, 0, 0], end = [3, 0, 0]}

[[crowd.effects]]
kind = "look_at"
target = [0, 1.6, 4]

[[crowd.attachments]]
model = "lamp"
joint = "LeftHand"
offset = [0, -0.05, 0.1]
rotation = [10, 20, 30]

[[crowd.attachments]]
model = "crate"
joint = "HeadTop_End"
offset = [0, 0.1, 0]
fraction = 0.5

[output]
path = "carry.mp4"
resolution = [64, 48]
duration = 0.2
"""


def write_scene(tmp_path, text, name="carry.toml"):
    trimesh.creation.box(extents=(0.4, 0.4, 0.2)).export(tmp_path / "crate.stl")
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def check_carried(run, steps=5):
    """Every prop of the run sits at its carrier's joint @ offset, and at a fixed distance in metres."""
    world, scene = run.world, run.scene
    distances = {}
    for f in range(steps):
        run.travel(DT)
        world.step(DT)
        for k, c in enumerate(run.carried):
            parent_model = scene.models[scene.crowd[c.group]["model"]]
            joint = joint_world(world, parent_model, c.parents, c.joint)
            place = placed(world, c.model, c.props)
            np.testing.assert_allclose(place, joint @ c.offset, atol=3e-6)
            d = np.linalg.norm(place[:, :3, 3] - joint[:, :3, 3], axis=1)
            distances.setdefault(k, d)
            np.testing.assert_allclose(d, distances[k], atol=1e-5)
    return distances


def test_scene_attachments_keep_props_at_their_offset_in_metres(tmp_path):
    scene = read_scene(write_scene(tmp_path, CARRY), assets=ASSETS)
    run = build(scene)
    lamp, crate = run.carried
    assert len(lamp.props) == 10 and 0 < len(crate.props) < 10  # fraction 0.5, seeded
    assert lamp.model.name == "lantern" and crate.model.name == "crate"
    again = build(read_scene(write_scene(tmp_path, CARRY), assets=ASSETS))
    np.testing.assert_array_equal(again.carried[1].parents, crate.parents)  # the choice is deterministic
    distances = check_carried(run)
    np.testing.assert_allclose(distances[0], np.hypot(0.05, 0.1), atol=1e-5)  # metres, whatever the scale
    np.testing.assert_allclose(distances[1], 0.1, atol=1e-5)
    spec = {"offset": [0, 0, 0], "rotation": [0, 0, 0], "scale": 1.0}
    np.testing.assert_allclose(attachment_offset(spec, 0.5, 2.0, "+Z")[:3, :3] @ [0, 0, 1], [0, 4, 0], atol=1e-12)


def test_carry_scene_keeps_the_chainsaw_at_the_hand():
    asset("bvh/cmu_motionbuilder/walk.bvh")
    asset("md5/simplecube/SimpleCube.md5mesh")
    scene = read_scene(ROOT / "scenes" / "carry.toml", assets=ASSETS)
    run = build(scene)
    saw = run.carried[0]
    assert saw.model.name == "SimpleCube" and saw.joint == "RightHand"
    assert scene.crowd[saw.group]["model"] == "walker"
    assert {c.model.name for c in run.carried} == {"SimpleCube", "lantern", "box", "sword"}
    distances = check_carried(run, steps=8)
    np.testing.assert_allclose(distances[0], 0.14, atol=1e-5)  # the offset, in metres
    place = placed(run.world, saw.model, saw.props)[0]
    edge = np.cbrt(np.linalg.det(place[:3, :3])) * np.ptp(saw.model.mesh.positions, axis=0)
    assert np.all((0.2 <= edge) & (edge <= 0.3))  # a 20-30 cm box in the world


def scene_problems(tmp_path, text):
    with pytest.raises(SceneError) as e:
        read_scene(write_scene(tmp_path, text), assets=ASSETS)
    return e.value.report()


def test_scene_attachment_errors_have_key_paths_lines_and_suggestions(tmp_path):
    report = scene_problems(tmp_path, CARRY.replace('joint = "LeftHand"', 'jiont = "LeftHand"'))
    assert 'crowd[0].attachments[0].jiont: unknown key; did you mean "joint"?' in report
    assert "crowd[0].attachments[0].joint: missing required key" in report
    text = CARRY.replace('joint = "LeftHand"', 'joint = "LeftHnd"')
    line = textwrap.dedent(text).splitlines().index('joint = "LeftHnd"') + 1
    assert scene_problems(tmp_path, text) == (
        f"{tmp_path / 'carry.toml'}: crowd[0].attachments[0].joint: model 'person' has no joint 'LeftHnd'; "
        f'did you mean "LeftHand"? (line {line})')
    report = scene_problems(tmp_path, CARRY.replace('model = "lamp"', 'model = "lamps"'))
    assert "crowd[0].attachments[0].model: no model named 'lamps' in [models]; did you mean \"lamp\"?" in report
    report = scene_problems(tmp_path, CARRY.replace('model = "lamp"', 'model = "person"'))
    assert "crowd[0].attachments[0].model: model 'person' cannot carry itself" in report
    report = scene_problems(tmp_path, CARRY.replace("fraction = 0.5", "fraction = 2\nscale = 0"))
    assert "crowd[0].attachments[1].fraction: expected a number between 0 and 1, got 2" in report
    assert "crowd[0].attachments[1].scale: expected a positive number, got 0" in report
    report = scene_problems(tmp_path, CARRY.replace("fraction = 0.5", 'clip = "wlak"'))
    assert "crowd[0].attachments[1].clip: model 'crate' has no clip 'wlak'; its clips: (none)" in report
    report = scene_problems(tmp_path, CARRY.replace('path = "procedural:lantern"', 'path = "procedural:lanter"'))
    assert "models.lamp.path: unknown procedural model 'procedural:lanter'" in report
    cycle = CARRY + textwrap.dedent("""
        [[crowd]]
        model = "lamp"
        [[crowd.attachments]]
        model = "person"
        joint = "root"
        """)
    assert "model 'lamp' cannot carry 'person', which carries it back" in scene_problems(tmp_path, cycle)

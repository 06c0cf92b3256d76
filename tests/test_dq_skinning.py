"""Dual-quaternion skinning (systems.dq_skinning) against a numpy implementation written from the
paper (tests.npref.skin_dq, scipy's rotations), the candy wrapper on Khronos RiggedSimple judged
by the distance of every vertex from the twist axis and by enclosed volume, antipodal palettes,
scale, mesh levels, and the scene key."""

import dataclasses

import numpy as np
import pytest

from oslecs import ApiError, World, load
from oslecs.model import Primitive, with_skinning
from oslecs.transforms import quat_from_axis_angle, quat_multiply
from systems.local_to_model import local_to_model
from systems.skinning import LANES, skin_meshes
from tests.npref import skin, skin_dq
from tests.shared import ASSETS, asset
from tests.synth import random_model, random_quats


def _posed(model, n, seed, scale=None):
    """A table of ``n`` characters of ``model`` in random local poses (``scale``: "uniform" or
    "any" random local scales), their joint matrices made."""
    rng = np.random.default_rng(seed)
    world = World()
    world.spawn(model, n)
    table = world.table(model)
    c = table.columns
    j = model.skeleton.num_joints
    c["local_translation"][:n] = rng.normal(size=(n, j, 3))
    c["local_rotation"][:n] = random_quats(rng, n * j).reshape(n, j, 4)
    if scale == "uniform":
        c["local_scale"][:n] = rng.uniform(0.5, 1.5, size=(n, j, 1))
    elif scale == "any":
        c["local_scale"][:n] = rng.uniform(0.5, 1.5, size=(n, j, 3))
    local_to_model(table)
    return table, c


@pytest.mark.parametrize("influences, scale", [(1, None), (4, None), (8, None), (4, "uniform")])
def test_matches_numpy_dual_quaternions(influences, scale):
    model = with_skinning(random_model(influences, joints=8, vertices=80, influences=influences), "dual_quaternion")
    n = LANES + 3  # more rows than a block: the kernel has no blocks, but the table has the lanes' padding
    table, c = _posed(model, n, influences, scale)
    skin_meshes(table)
    for i in range(n):
        pos, nrm = skin_dq(model.mesh, c["world_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=2e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=2e-4)


def test_one_influence_is_the_joints_matrix_under_any_scale():
    """A vertex of one joint moves with that joint's whole matrix (non-uniform scale included):
    the dual quaternion carries the rotation and translation, K the rest."""
    model = random_model(21, joints=6, vertices=50, influences=1)
    dq = with_skinning(model, "dual_quaternion")
    for m in (model, dq):
        table, c = _posed(m, 3, 4, scale="any")
        skin_meshes(table)
        for i in range(3):
            pos, nrm = skin(m.mesh, c["world_matrices"][i].astype(float))
            np.testing.assert_allclose(c["vertices"][i], pos, atol=2e-4, rtol=1e-5)
            np.testing.assert_allclose(c["normals"][i], nrm, atol=2e-4)


def test_rest_pose_reproduces_bind_positions():
    model = with_skinning(random_model(5, joints=6, vertices=30, influences=3), "dual_quaternion")
    world = World()
    world.spawn(model, 2)
    np.testing.assert_allclose(world.vertices(model)[1], model.mesh.positions, atol=1e-4)
    np.testing.assert_allclose(world.normals(model)[1], model.mesh.normals, atol=1e-4)


def _two_bone_ring(weights):
    """A root and a child one unit up +y; a ring of 24 vertices of radius 1 around y at height 1,
    weighted ``weights`` (root, child), every other vertex listing its influences the other way round."""
    from oslecs.model import Model, Skeleton, SkinnedMesh

    angle = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(angle), np.ones_like(angle), np.sin(angle)], axis=1).astype(np.float32)
    sk = Skeleton(names=("root", "child"), parents=np.array([-1, 0]),
                  rest_translation=np.array([[0, 0, 0], [0, 1, 0]], np.float32),
                  rest_rotation=np.array([[0, 0, 0, 1], [0, 0, 0, 1]], np.float32),
                  rest_scale=np.ones((2, 3), np.float32))
    inv = np.stack([np.eye(4), np.eye(4)]).astype(np.float32)
    inv[1, 1, 3] = -1.0
    mesh = SkinnedMesh(positions=ring, normals=ring * np.array([1, 0, 1], np.float32),
                       influence_joints=np.tile(np.array([[0, 1], [1, 0]], np.int32), (12, 1)),
                       influence_weights=np.tile(np.array([weights, weights[::-1]], np.float32), (12, 1)),
                       palette_joints=np.array([0, 1], np.int32), palette_inverse_bind=inv,
                       primitives=(Primitive("ring", 0, 24, np.zeros((0, 3), np.int32)),))
    return Model(name="ring", skeleton=sk, mesh=mesh)


@pytest.mark.parametrize("degrees", [179.9999, 180.0, 180.0001, 90.0, 270.0])
def test_a_twist_near_half_a_turn_turns_the_whole_ring_one_way(degrees):
    """The child twisted about the ring's axis: every vertex of the 50/50 ring turns by the same
    angle and keeps its radius (near 180 degrees, the two signs of a quaternion must not send
    neighbouring vertices opposite ways round, whichever influence a vertex lists first)."""
    model = with_skinning(_two_bone_ring([0.5, 0.5]), "dual_quaternion")
    world = World()
    world.spawn(model, 1)
    table = world.table(model)
    c = table.columns
    c["local_translation"][0] = model.skeleton.rest_translation
    c["local_rotation"][0, 1] = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(degrees))
    local_to_model(table)
    skin_meshes(table)
    v = c["vertices"][0].astype(float)
    rest = model.mesh.positions.astype(float)
    np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 2]), 1.0, atol=1e-5)  # no shrinking
    np.testing.assert_allclose(v[:, 1], 1.0, atol=1e-5)
    turn = np.angle(np.exp(1j * (np.arctan2(v[:, 2], v[:, 0]) - np.arctan2(rest[:, 2], rest[:, 0]))))
    assert np.ptp(np.unwrap(turn)) < 1e-4, turn  # one angle for the whole ring
    half = np.radians(degrees if degrees <= 180.0001 else degrees - 360) / 2
    assert abs(abs(turn[0]) - abs(half)) < 1e-3  # half the twist, the shorter way round
    lbs = _two_bone_ring([0.5, 0.5])  # linear blend skinning, for contrast
    world.spawn(lbs, 1)
    t = world.table(lbs)
    t.columns["local_translation"][0] = lbs.skeleton.rest_translation
    t.columns["local_rotation"][0, 1] = c["local_rotation"][0, 1]
    local_to_model(t)
    skin_meshes(t)
    radius = np.hypot(t.columns["vertices"][0][:, 0], t.columns["vertices"][0][:, 2])
    assert radius.max() < abs(np.cos(half)) + 1e-4  # the candy wrapper: LBS shrinks the ring by cos(half)


def _volume(p, triangles):
    a, b, c = p[triangles[:, 0]], p[triangles[:, 1]], p[triangles[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6


def _refined(mesh, times):
    """``mesh`` with every triangle split in four ``times`` times, positions, normals and weights
    interpolated linearly along the edges (a denser tessellation of the same rig)."""
    p, nrm = mesh.positions.astype(float), mesh.normals.astype(float)
    weights = np.zeros((len(p), int(mesh.palette_joints.shape[0])))
    for k in range(mesh.max_influences):
        np.add.at(weights, (np.arange(len(p)), mesh.influence_joints[:, k]), mesh.influence_weights[:, k])
    tris = np.concatenate([pr.triangles for pr in mesh.primitives])
    for _ in range(times):
        edges = {}
        points, normals, w = list(p), list(nrm), list(weights)

        def middle(a, b):
            key = (min(a, b), max(a, b))
            if key not in edges:
                edges[key] = len(points)
                points.append((p[a] + p[b]) / 2)
                normals.append((nrm[a] + nrm[b]) / 2)
                w.append((weights[a] + weights[b]) / 2)
            return edges[key]

        out = []
        for a, b, c in tris:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            out += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        p, nrm, weights, tris = np.array(points), np.array(normals), np.array(w), np.array(out)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
    return dataclasses.replace(
        mesh, positions=p.astype(np.float32), normals=nrm.astype(np.float32),
        influence_joints=np.tile(np.arange(weights.shape[1], dtype=np.int32), (len(p), 1)),
        influence_weights=weights.astype(np.float32), uvs=None, colors=None,
        primitives=(Primitive("refined", 0, len(p), tris.astype(np.int32), mesh.primitives[0].material),))


def _skinned(model, rotation=None):
    """Vertices of one character of ``model`` at rest, Bone.001's local rotation replaced by
    ``rotation``."""
    sk = model.skeleton
    world = World()
    world.spawn(model, 1)
    table = world.table(model)
    c = table.columns
    c["local_translation"][0], c["local_rotation"][0] = sk.rest_translation, sk.rest_rotation
    c["local_scale"][0] = sk.rest_scale
    if rotation is not None:
        c["local_rotation"][0, sk.names.index("Bone.001")] = rotation
    local_to_model(table)
    skin_meshes(table)
    return c["vertices"][0].astype(float)


def _twisted(model, degrees):
    """``(rest, twisted, origin, axis)``: the skinned vertices of ``model`` at rest and with
    RiggedSimple's Bone.001 twisted by ``degrees`` about the cylinder's axis through the joint,
    and that axis (the frame is the skinned mesh's: the cylinder is the mesh's z)."""
    sk = model.skeleton
    joint = sk.names.index("Bone.001")
    rest = _skinned(model)
    z = model.mesh.positions[:, 2]
    axis = rest[z > z.max() - 1e-3].mean(axis=0) - rest[z < z.min() + 1e-3].mean(axis=0)
    axis /= np.linalg.norm(axis)
    local = np.linalg.inv(sk.rest_world[joint][:3, :3]) @ axis
    twist = quat_from_axis_angle(local / np.linalg.norm(local), np.radians(degrees))
    twisted = _skinned(model, quat_multiply(sk.rest_rotation[joint].astype(float), twist))
    return rest, twisted, sk.rest_world[joint][:3, 3], axis


def _from_axis(p, origin, axis):
    """``(distance from the line, position along it)`` of points ``p``."""
    d = p - origin
    along = d @ axis
    return np.linalg.norm(d - along[:, None] * axis, axis=1), along


@pytest.fixture(scope="module")
def rigged_simple():
    model = load(asset("gltf/khronos/RiggedSimple.glb"))
    assert np.allclose(np.ptp(model.mesh.positions[:, :2], axis=0), 2.0)  # a cylinder about z, radius 1
    return model


@pytest.mark.parametrize("degrees", [45, 90, 135, 180])
def test_candy_wrapper_every_vertex_keeps_its_distance_from_the_axis(rigged_simple, degrees):
    """Dual quaternions turn each vertex about the twist axis (Bone.001's, along the cylinder) and
    keep its distance from it; linear blend skinning scales a blended vertex's distance by
    ``|w0 + w1 exp(i angle)|`` (0.48 for RiggedSimple's 0.74/0.26 ring at 180 degrees)."""
    rest, dq, origin, axis = _twisted(with_skinning(rigged_simple, "dual_quaternion"), degrees)
    _, lbs, _, _ = _twisted(rigged_simple, degrees)
    r_rest, z_rest = _from_axis(rest, origin, axis)
    assert 0.9 < r_rest.max() < 1.1  # the axis runs inside the cylinder (radius 1)
    r_dq, z_dq = _from_axis(dq, origin, axis)
    np.testing.assert_allclose(r_dq, r_rest, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(z_dq, z_rest, atol=1e-4)
    blended = rigged_simple.mesh.influence_weights.min(axis=1) > 0
    assert blended.sum() == 32
    weights = np.sort(rigged_simple.mesh.influence_weights[blended], axis=1)
    expected = np.abs(weights[:, 1] + weights[:, 0] * np.exp(1j * np.radians(degrees)))
    r_lbs, _ = _from_axis(lbs[blended], origin, axis)
    np.testing.assert_allclose(r_lbs / r_rest[blended], expected, rtol=1e-4)


def test_candy_wrapper_keeps_the_volume_of_a_dense_tessellation(rigged_simple):
    """RiggedSimple's cylinder has three rings: a twist that large between two rings flattens the
    triangles joining them whatever the skinning (the enclosed volume at 180 degrees: 0.69 with
    either method). On the same rig tessellated finely (weights interpolated along the edges), dual
    quaternions keep the volume within 5% at 180 degrees; linear blend skinning loses it."""
    model = dataclasses.replace(rigged_simple, mesh=_refined(rigged_simple.mesh, 3), levels=())
    tris = model.mesh.primitives[0].triangles
    rest = _volume(model.mesh.positions.astype(float), tris)
    ratios = {}
    for method in ("linear", "dual_quaternion"):
        for degrees in (90, 180):
            _, v, _, _ = _twisted(with_skinning(model, method), degrees)
            ratios[method, degrees] = _volume(v, tris) / rest
    assert ratios["dual_quaternion", 180] >= 0.95 and ratios["dual_quaternion", 90] >= 0.98, ratios
    assert ratios["linear", 180] < 0.9 and ratios["linear", 180] < ratios["dual_quaternion", 180] - 0.1, ratios


def test_mesh_levels_are_skinned_by_dual_quaternions_too(tmp_path, monkeypatch):
    from oslecs.humanoid import humanoid
    from oslecs.lod import with_mesh_levels

    monkeypatch.setenv("OSLECS_CACHE_DIR", str(tmp_path / "cache"))
    model = with_skinning(with_mesh_levels(humanoid(), 2), "dual_quaternion")
    assert len(model.levels) == 2 and model.skinning == "dual_quaternion"
    chosen = [0, 1, 2, 1, 0]
    world = World()
    ids = world.spawn(model, len(chosen), clip="walk", time=np.linspace(0, 1, len(chosen)))
    world.set_mesh_level(ids, chosen)
    world.step(0.1)
    joints = world.joint_world_matrices(model)
    for i, level in enumerate(chosen):
        mesh = model.mesh if level == 0 else model.levels[level - 1].mesh
        pos, nrm = skin_dq(mesh, joints[i].astype(float))
        np.testing.assert_allclose(world.level_vertices(model, level)[i], pos, atol=2e-4, rtol=1e-5)
        np.testing.assert_allclose(world.level_normals(model, level)[i], nrm, atol=2e-4)


def test_api_and_scene_key(tmp_path):
    from tests.test_scene import problems, read_scene, write

    with pytest.raises(ApiError, match="skinning: expected one of 'linear', 'dual_quaternion'"):
        with_skinning(random_model(1), "dq")
    text = """
    [models.p]
    path = "procedural:humanoid"
    skinning = "dual_quaternion"
    [[crowd]]
    model = "p"
    clip = "walk"
    """
    assert read_scene(write(tmp_path, text), assets=ASSETS).models["p"].skinning == "dual_quaternion"
    assert read_scene(write(tmp_path, text.replace('skinning = "dual_quaternion"', "")),
                      assets=ASSETS).models["p"].skinning == "linear"
    report = problems(tmp_path, text.replace('"dual_quaternion"', '"dual"')).report()
    assert "models.p.skinning" in report and "dual_quaternion" in report

"""glTF 2.0 loader: three.js reference numbers, accessor decoding, malformed files."""

from __future__ import annotations

import base64
import json
import math
import struct
import subprocess
import sys
import warnings

import numpy as np
import pytest

import oslecs
from oslecs import FormatError, FormatWarning
from oslecs.formats import gltf
from oslecs.formats.gltf_accessors import Accessors
from oslecs.transforms import compose_trs, quat_from_axis_angle

from .npref import evaluate_numpy
from .shared import EVALUATORS, asset, reference, reference_files

GLTF_ASSETS = [
    "gltf/khronos/CesiumMan.glb",
    "gltf/khronos/RiggedFigure.glb",
    "gltf/khronos/RiggedSimple.glb",
    "gltf/khronos/Fox.glb",
    "gltf/khronos/SimpleSkin.gltf",
    "gltf/quaternius/robot.glb",
    "gltf/greenman/greenman.glb",
]
#: Every glTF file the shared reference covers (its index), so a file added there is tested here.
REFERENCED = reference_files("gltf")


# ------------------------------------------------------------------------------- reference tests
def check_gltf_against_reference(relpath, evaluate):
    """Compare a loaded asset with the three.js reference at rest and at every sample.

    ``evaluate(model, clip_name, t)`` returns ``(world (J, 4, 4), vertices (V, 3), ...)`` with the
    vertices in the model's concatenated vertex order (``clip_name`` None = rest pose).
    """
    path = asset(relpath)
    ref = reference(relpath)
    model = oslecs.load(path)
    rest_ref = np.concatenate([np.asarray(v, float).reshape(-1, 3) for v in ref["rest"]["vertices"]])
    size = float(np.ptp(rest_ref, axis=0).max())
    tol = 1e-4 * size
    rot_tol = 1e-5
    if relpath.endswith("SimpleSkin.gltf"):
        # SimpleSkin's rotation keys are not unit quaternions (|q| = 0.99985); three uses them
        # as they are (joint matrices scaled by |q|^2), we normalise them, so we differ from the
        # reference by up to ~3e-4 in the matrices and ~5e-4 in the vertices (reference README).
        tol, rot_tol = 1e-3, 1e-3
    if relpath.endswith("BrainStem.glb"):
        # rotation keys up to 9.6e-6 off unit length: three uses them as stored outside its lerps
        # (matrices scaled by |q|^2, up to 2e-5), we normalise them (reference README, notes)
        rot_tol = 5e-5
    joint_of_node = model.metadata["joint_of_node"]
    joints = [joint_of_node[j["node"]] for j in ref["joints"]]
    for j, rj in zip(joints, ref["joints"]):
        assert model.skeleton.names[j] == (rj["name"] if rj["name"] else f"node_{rj['node']}")
        if rj["parent_node"] is not None:
            assert model.skeleton.parents[j] == joint_of_node[rj["parent_node"]]
    sources = list(model.metadata["primitive_sources"])
    ranges = []
    for rp in ref["primitives"]:
        k = sources.index((rp["node"], rp["mesh"], rp["primitive"]))
        prim = model.mesh.primitives[k]
        assert prim.vertex_count == rp["vertex_count"]
        sel = np.arange(prim.vertex_count) if rp["vertex_indices"] is None else np.asarray(rp["vertex_indices"])
        ranges.append(prim.vertex_start + sel)
    assert model.mesh.num_vertices == sum(rp["vertex_count"] for rp in ref["primitives"])

    states = [("rest", None, 0.0, ref["rest"])]
    for anim in ref["animations"]:
        clip = model.clip(anim["three_name"])
        assert clip.duration == pytest.approx(anim["duration"], abs=1e-6)
        states += [(anim["three_name"], anim["three_name"], s["t"], s) for s in anim["samples"]]
    errors = {"position": 0.0, "rotation/scale": 0.0, "translation": 0.0, "vertices": 0.0}
    worst = {}
    for label, clip_name, t, state in states:
        world, verts = evaluate(model, clip_name, t)[:2]
        world = np.asarray(world, float)[joints]
        ref_pos = np.asarray(state["joints"]["world_position"], float)
        ref_mat = np.asarray(state["joints"]["world_matrix"], float).reshape(-1, 4, 4).transpose(0, 2, 1)
        some = len(joints) > 0  # a file of rigid morph meshes has no skin joints
        diffs = {
            "position": np.abs(world[:, :3, 3] - ref_pos).max() if some else 0.0,
            # relative to the matrices' scale (FBX2glTF rigs carry x100 armature scales)
            "rotation/scale": np.abs(world[:, :3, :3] - ref_mat[:, :3, :3]).max()
            / max(1.0, np.linalg.norm(ref_mat[:, :3, :3], axis=1).max()) if some else 0.0,
            "translation": np.abs(world[:, :3, 3] - ref_mat[:, :3, 3]).max() if some else 0.0,
            "vertices": max(np.abs(np.asarray(verts, float)[r] - np.asarray(v, float).reshape(-1, 3)).max()
                            for r, v in zip(ranges, state["vertices"])),
        }
        for k, d in diffs.items():
            if d > errors[k]:
                errors[k], worst[k] = float(d), f"{label} t={t}"
    limits = {"position": tol, "rotation/scale": rot_tol, "translation": tol, "vertices": tol}
    bad = {k: (errors[k], limits[k], worst[k]) for k in errors if errors[k] > limits[k]}
    assert not bad, f"{relpath}: (max error, tolerance, where) {bad}; model size {size:.3g}"
    return errors


@EVALUATORS
@pytest.mark.parametrize("relpath", REFERENCED)
def test_against_three_reference(relpath, evaluate):
    check_gltf_against_reference(relpath, evaluate)


@pytest.mark.parametrize("relpath", GLTF_ASSETS)
def test_pygltflib_reader_gives_the_same_model(relpath):
    path = asset(relpath)
    a, b = oslecs.load(path), oslecs.load(path, reader="pygltflib")
    for name in ("positions", "normals", "influence_joints", "influence_weights", "palette_joints",
                 "palette_inverse_bind"):
        np.testing.assert_array_equal(getattr(a.mesh, name), getattr(b.mesh, name))
    np.testing.assert_array_equal(a.skeleton.inverse_bind, b.skeleton.inverse_bind)
    assert a.skeleton.names == b.skeleton.names and list(a.clips) == list(b.clips)
    for name in a.clips:
        np.testing.assert_array_equal(a.clips[name].values, b.clips[name].values)


def test_asset_summaries():
    cesium = oslecs.load(asset("gltf/khronos/CesiumMan.glb"))
    assert cesium.units == "m" and cesium.up_axis == "+Y" and cesium.metadata["format"] == "gltf"
    assert cesium.skeleton.num_joints == 22 and cesium.mesh.num_vertices == 3273
    assert cesium.mesh.num_triangles == 4672 and list(cesium.clips) == ["animation_0"]
    tex = cesium.mesh.primitives[0].material.texture
    assert tex.mime_type == "image/jpeg" and tex.data[:3] == b"\xff\xd8\xff"
    assert cesium.mesh.uvs is not None and cesium.mesh.colors is None
    fox = oslecs.load(asset("gltf/khronos/Fox.glb"))
    assert list(fox.clips) == ["Survey", "Walk", "Run"] and fox.mesh.num_triangles == 576
    robot = oslecs.load(asset("gltf/quaternius/robot.glb"))
    assert len(robot.mesh.primitives) == 19 and robot.mesh.num_vertices == 7218 and len(robot.clips) == 14
    simple = oslecs.load(asset("gltf/khronos/SimpleSkin.gltf"))
    assert simple.skeleton.names == ("node_0", "node_1", "node_2")
    for m in (cesium, fox, robot, simple):
        nj = m.metadata["node_of_joint"]
        assert [m.metadata["joint_of_node"][n] for n in nj] == list(range(m.skeleton.num_joints))


# ------------------------------------------------------------------------------ hand-built files
CT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Builder:
    """A small glTF document with one binary buffer, written as .glb or .gltf."""

    def __init__(self):
        self.bin = bytearray()
        self.doc = {"asset": {"version": "2.0"}, "buffers": [], "bufferViews": [], "accessors": [],
                    "nodes": [], "meshes": []}

    def view(self, data: bytes, stride=None) -> int:
        self.bin += b"\0" * (-len(self.bin) % 4)
        bv = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if stride:
            bv["byteStride"] = stride
        self.bin += data
        self.doc["bufferViews"].append(bv)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, view, ctype, type_, count, offset=0, normalized=False, **extra) -> int:
        acc = {"componentType": ctype, "type": type_, "count": count, **extra}
        if view is not None:
            acc["bufferView"] = view
        if offset:
            acc["byteOffset"] = offset
        if normalized:
            acc["normalized"] = True
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def add(self, values, type_, ctype=5126, normalized=False) -> int:
        a = np.asarray(values).astype(CT[ctype])
        count = a.size // WIDTH[type_]
        return self.accessor(self.view(a.tobytes()), ctype, type_, count, normalized=normalized)

    def node(self, **fields) -> int:
        self.doc["nodes"].append(fields)
        return len(self.doc["nodes"]) - 1

    def mesh(self, primitives, name=None) -> int:
        m = {"primitives": primitives}
        if name:
            m["name"] = name
        self.doc["meshes"].append(m)
        return len(self.doc["meshes"]) - 1

    def triangle(self, offset=(0, 0, 0), **attrs):
        pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float) + offset
        return {"attributes": {"POSITION": self.add(pos, "VEC3"), **attrs}}

    def animation(self, channels, name=None):
        """channels: (node, path, times, values, interpolation)."""
        anim = {"channels": [], "samplers": []}
        if name is not None:
            anim["name"] = name
        for node, path, times, values, how in channels:
            width = {"translation": "VEC3", "rotation": "VEC4", "scale": "VEC3", "weights": "SCALAR"}[path]
            anim["samplers"].append({"input": self.add(times, "SCALAR"), "output": self.add(values, width),
                                     "interpolation": how})
            anim["channels"].append({"sampler": len(anim["samplers"]) - 1, "target": {"node": node, "path": path}})
        self.doc.setdefault("animations", []).append(anim)

    def write(self, dirpath, name="model", kind="glb"):
        doc = json.loads(json.dumps(self.doc))
        blob = bytes(self.bin) + b"\0" * (-len(self.bin) % 4)
        doc["buffers"] = [{"byteLength": len(blob)}]
        if kind == "glb":
            path = dirpath / f"{name}.glb"
            text = json.dumps(doc).encode()
            text += b" " * (-len(text) % 4)
            body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
            path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
            return path
        path = dirpath / f"{name}.gltf"
        if kind == "data":
            doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        else:
            (dirpath / f"{name} data.bin").write_bytes(blob)
            doc["buffers"][0]["uri"] = f"{name}%20data.bin"
        path.write_text(json.dumps(doc, indent=1))
        return path


def accessors_of(path):
    doc, bin_chunk = gltf._read_document(path)
    return Accessors(path, doc, bin_chunk)


KINDS = ["glb", "data", "bin"]


@pytest.mark.parametrize("kind", KINDS)
def test_interleaved_byte_stride(tmp_path, kind):
    b = Builder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4")
    uv = np.array([[0, 0], [65535, 0], [0, 32768]], "<u2")
    col = np.array([[255, 0, 0, 255], [0, 255, 0, 128], [0, 0, 255, 0]], "<u1")
    stride = 24  # 12 + 4 + 4, padded to 24
    rows = b"".join(p.tobytes() + u.tobytes() + c.tobytes() + b"\0" * 4 for p, u, c in zip(pos, uv, col))
    v = b.view(rows, stride=stride)
    prim = {"attributes": {"POSITION": b.accessor(v, 5126, "VEC3", 3),
                           "TEXCOORD_0": b.accessor(v, 5123, "VEC2", 3, offset=12, normalized=True),
                           "COLOR_0": b.accessor(v, 5121, "VEC4", 3, offset=16, normalized=True)}}
    b.node(mesh=b.mesh([prim]))
    model = oslecs.load(b.write(tmp_path, kind=kind))
    np.testing.assert_array_equal(model.mesh.positions, pos)
    np.testing.assert_allclose(model.mesh.uvs, uv / 65535.0, atol=1e-7)
    np.testing.assert_allclose(model.mesh.colors, col / 255.0, atol=1e-7)
    np.testing.assert_allclose(model.mesh.normals, [[0, 0, 1]] * 3)  # computed from the triangle
    assert model.mesh.primitives[0].triangles.tolist() == [[0, 1, 2]]  # non-indexed


def test_normalized_integer_decoding(tmp_path):
    b = Builder()
    ub = b.add([0, 128, 255, 1], "VEC4", 5121, normalized=True)
    us = b.add([0, 32768, 65535, 1], "VEC4", 5123, normalized=True)
    sb = b.add([-128, -127, 0, 127], "VEC4", 5120, normalized=True)
    ss = b.add([-32768, -32767, 0, 32767], "VEC4", 5122, normalized=True)
    raw = b.add([-128, 3, 0, 127], "VEC4", 5120)  # not normalized: the integers themselves
    b.node()
    acc = accessors_of(b.write(tmp_path))
    np.testing.assert_allclose(acc.read(ub, "t")[0], [0, 128 / 255, 1, 1 / 255])
    np.testing.assert_allclose(acc.read(us, "t")[0], [0, 32768 / 65535, 1, 1 / 65535])
    np.testing.assert_allclose(acc.read(sb, "t")[0], [-1, -1, 0, 1])
    np.testing.assert_allclose(acc.read(ss, "t")[0], [-1, -1, 0, 1])
    np.testing.assert_array_equal(acc.read(raw, "t")[0], [-128, 3, 0, 127])


def test_normalized_short_rotation_output(tmp_path):
    b = Builder()
    b.node(name="spin")
    s = 23170  # ~ 32767 * sin(45 deg): a 90 degree turn about z
    b.animation([(0, "rotation", [0.0, 1.0], [[0, 0, 0, 1]] * 2, "LINEAR")])
    b.doc["animations"][0]["samplers"][0]["output"] = b.add([[0, 0, 0, 32767], [0, 0, s, s]], "VEC4", 5122,
                                                            normalized=True)
    model = oslecs.load(b.write(tmp_path))
    _, q, _ = model.clips["animation_0"].track(0, 1)
    np.testing.assert_allclose(q, [[0, 0, 0, 1], [0, 0, math.sqrt(0.5), math.sqrt(0.5)]], atol=1e-6)


def test_sparse_and_missing_buffer_view(tmp_path):
    b = Builder()
    base = b.add(np.arange(12, dtype=float).reshape(4, 3), "VEC3")
    idx = b.view(np.array([1, 3], "<u2").tobytes())
    vals = b.view(np.array([[10, 11, 12], [30, 31, 32]], "<f4").tobytes())
    sparse = {"count": 2, "indices": {"bufferView": idx, "componentType": 5123},
              "values": {"bufferView": vals}}
    over_base = b.accessor(b.doc["accessors"][base]["bufferView"], 5126, "VEC3", 4, sparse=sparse)
    over_zeros = b.accessor(None, 5126, "VEC3", 4, sparse=sparse)
    zeros = b.accessor(None, 5126, "VEC2", 5)
    b.node()
    acc = accessors_of(b.write(tmp_path))
    np.testing.assert_array_equal(acc.read(over_base, "t"),
                                  [[0, 1, 2], [10, 11, 12], [6, 7, 8], [30, 31, 32]])
    np.testing.assert_array_equal(acc.read(over_zeros, "t"),
                                  [[0, 0, 0], [10, 11, 12], [0, 0, 0], [30, 31, 32]])
    np.testing.assert_array_equal(acc.read(zeros, "t"), np.zeros((5, 2)))
    np.testing.assert_array_equal(acc.read(base, "t"), np.arange(12).reshape(4, 3))  # base untouched


def test_sparse_positions_end_to_end(tmp_path):
    b = Builder()
    idx = b.view(np.array([2], "<u1").tobytes())
    vals = b.view(np.array([0, 2, 0], "<f4").tobytes())
    pos = b.accessor(None, 5126, "VEC3", 3, sparse={"count": 1, "indices": {"bufferView": idx, "componentType": 5121},
                                                    "values": {"bufferView": vals}})
    b.node(mesh=b.mesh([{"attributes": {"POSITION": pos}}]))
    model = oslecs.load(b.write(tmp_path, kind="data"))
    np.testing.assert_array_equal(model.mesh.positions, [[0, 0, 0], [0, 0, 0], [0, 2, 0]])


def test_step_and_cubicspline(tmp_path):
    b = Builder()
    b.node(name="stepper")
    b.node(name="spline")
    b.animation([
        (0, "translation", [0.0, 1.0, 2.0], [[0, 0, 0], [5, 0, 0], [9, 0, 0]], "STEP"),
        # keys at t=0 (x=0, out-tangent 2) and t=2 (x=1, in-tangent 0); in/value/out per key
        (1, "translation", [0.0, 2.0], [[7, 7, 7], [0, 0, 0], [2, 0, 0], [0, 0, 0], [1, 0, 0], [7, 7, 7]],
         "CUBICSPLINE"),
    ], name="moves")
    model = oslecs.load(b.write(tmp_path))
    clip = model.clips["moves"]
    assert clip.duration == 2.0
    assert clip.track(0, 0)[2] == oslecs.model.STEP and clip.track(1, 0)[2] == oslecs.model.CUBICSPLINE
    expected = {0.5: (0, 0.71875), 1.0: (5, 1.0), 1.5: (5, 1.03125), 2.5: (9, 1.0)}
    for t, (step_x, spline_x) in expected.items():
        world = evaluate_numpy(model, "moves", t)[0]
        assert world[0, 0, 3] == pytest.approx(step_x)
        # Hermite, s = t/2, dt = 2: (2s^3-3s^2+1)*0 + (s^3-2s^2+s)*2*2 + (-2s^3+3s^2)*1 + (s^3-s^2)*2*0
        s = min(t / 2, 1.0)
        assert spline_x == pytest.approx((s ** 3 - 2 * s * s + s) * 4 + (-2 * s ** 3 + 3 * s * s))
        assert world[1, 0, 3] == pytest.approx(spline_x)


def _skinned_leg(b, *, extra_influences=False):
    """Armature (non-joint, moved and turned) > Hip > Knee, skinned mesh under the Armature."""
    q_arm = quat_from_axis_angle([0, 1, 0], 0.5)
    b.node(name="Armature", translation=[0, 0, 5], rotation=q_arm.tolist(), children=[1, 3])
    b.node(name="Hip", translation=[0, 1, 0], children=[2])
    b.node(name="Knee", translation=[0, 1, 0])
    world = {0: compose_trs([0, 0, 5], q_arm, [1, 1, 1])}
    world[1] = world[0] @ compose_trs([0, 1, 0], [0, 0, 0, 1], [1, 1, 1])
    world[2] = world[1] @ compose_trs([0, 1, 0], [0, 0, 0, 1], [1, 1, 1])
    bind = np.stack([world[1], world[2]])
    ibm = b.add(np.linalg.inv(bind).transpose(0, 2, 1), "MAT4")
    b.doc["skins"] = [{"joints": [1, 2], "inverseBindMatrices": ibm}]
    pos = np.array([[0, 1, 0], [1, 1, 0], [0, 2, 0]], float)
    pos = (world[0] @ np.c_[pos, np.ones(3)].T).T[:, :3]  # bind-pose positions in world space
    if extra_influences:
        joints0 = b.add([[0, 1, 0, 1]] * 3, "VEC4", 5121)
        joints1 = b.add([[1, 0, 1, 0]] * 3, "VEC4", 5121)
        weights0 = b.add([[0.125] * 4] * 3, "VEC4")
        weights1 = b.add([[0.125] * 4] * 3, "VEC4")
        attrs = {"JOINTS_0": joints0, "WEIGHTS_0": weights0, "JOINTS_1": joints1, "WEIGHTS_1": weights1}
    else:
        attrs = {"JOINTS_0": b.add([[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0]], "VEC4", 5121),
                 "WEIGHTS_0": b.add([[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], "VEC4")}
    prim = {"attributes": {"POSITION": b.add(pos, "VEC3"), **attrs}}
    b.node(name="LegMesh", mesh=b.mesh([prim], name="leg"), skin=0, translation=[100, 0, 0])
    return world, pos


def test_non_joint_ancestor_and_ignored_mesh_node_transform(tmp_path):
    b = Builder()
    world, pos = _skinned_leg(b)
    q_bend = quat_from_axis_angle([0, 0, 1], math.pi / 2)
    b.animation([(2, "rotation", [0.0, 1.0], [[0, 0, 0, 1], q_bend.tolist()], "LINEAR")], name="bend")
    model = oslecs.load(b.write(tmp_path, kind="bin"))
    sk = model.skeleton
    assert sk.names == ("Armature", "Hip", "Knee", "LegMesh") and sk.parents.tolist() == [-1, 0, 1, 0]
    assert model.metadata["joint_of_node"] == (0, 1, 2, 3)
    np.testing.assert_allclose(sk.inverse_bind[1:3], np.linalg.inv(np.stack([world[1], world[2]])), atol=1e-6)
    np.testing.assert_allclose(sk.inverse_bind[0], np.linalg.inv(world[0]), atol=1e-6)  # unbound: inverse rest
    _, rest, _ = evaluate_numpy(model, None, 0.0)
    np.testing.assert_allclose(rest, pos, atol=1e-6)  # bind pose; the mesh node's +100 x is ignored
    _, bent, _ = evaluate_numpy(model, "bend", 1.0)
    knee = world[2] @ compose_trs([0, 0, 0], q_bend, [1, 1, 1]) @ np.linalg.inv(world[2])
    np.testing.assert_allclose(bent[:2], pos[:2], atol=1e-6)
    np.testing.assert_allclose(bent[2], (knee @ np.r_[pos[2], 1])[:3], atol=1e-6)


def test_eight_influences(tmp_path):
    b = Builder()
    world, pos = _skinned_leg(b, extra_influences=True)
    b.animation([(2, "translation", [0.0], [[0, 3, 0]], "LINEAR")], name="stretch")
    model = oslecs.load(b.write(tmp_path))
    assert model.mesh.max_influences == 8
    np.testing.assert_allclose(model.mesh.influence_weights, 0.125)
    _, verts, _ = evaluate_numpy(model, "stretch", 0.0)
    # half the weight on the knee, which moved 2 up along the armature's y axis
    np.testing.assert_allclose(verts, pos + [0, 1, 0], atol=1e-6)


def test_rigid_prop_on_child_of_joint(tmp_path):
    b = Builder()
    b.node(name="Arm", children=[1])
    b.node(name="Hand", translation=[1, 0, 0], children=[2])
    b.node(name="Sword", translation=[0, 1, 0], scale=[2, 2, 2], mesh=b.mesh([b.triangle()], name="sword"))
    b.animation([(1, "translation", [0.0, 1.0], [[1, 0, 0], [1, 0, 4]], "LINEAR")], name="swing")
    model = oslecs.load(b.write(tmp_path))
    assert model.mesh.palette_joints.tolist() == [2]
    np.testing.assert_allclose(model.mesh.palette_inverse_bind[0], np.eye(4))
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    _, rest, _ = evaluate_numpy(model, None, 0.0)
    np.testing.assert_allclose(rest, tri * 2 + [1, 1, 0], atol=1e-6)
    _, moved, _ = evaluate_numpy(model, "swing", 0.5)
    np.testing.assert_allclose(moved, tri * 2 + [1, 1, 2], atol=1e-6)


def test_several_meshes_and_primitives_in_node_order(tmp_path):
    b = Builder()
    m0 = b.mesh([b.triangle(offset=(0, 0, 10))])  # unnamed mesh_0, used by node 1
    uv = b.add([[0.5, 0.5]] * 3, "VEC2")
    col = b.add([[1, 0, 0]] * 3, "VEC3")
    strip = {"attributes": {"POSITION": b.add([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "VEC3")},
             "indices": b.add([0, 1, 2, 3], "SCALAR", 5123), "mode": 5}
    fan = {"attributes": {"POSITION": b.add([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "VEC3")},
           "indices": b.add([0, 1, 2, 3], "SCALAR", 5121), "mode": 6}
    points = {"attributes": {"POSITION": b.add([[0, 0, 0]], "VEC3")}, "mode": 0}
    m1 = b.mesh([b.triangle(TEXCOORD_0=uv, COLOR_0=col), strip, points, fan], name="body")
    b.node(mesh=m1, translation=[0, 0, 1])
    b.node(mesh=m0)
    with pytest.warns(FormatWarning, match=r"meshes\[1\]\.primitives\[2\].*points"):
        model = oslecs.load(b.write(tmp_path))
    mesh = model.mesh
    assert [p.name for p in mesh.primitives] == ["body/0", "body/1", "body/3", "mesh_0/0"]
    assert [p.vertex_start for p in mesh.primitives] == [0, 3, 7, 11] and mesh.num_vertices == 14
    assert model.metadata["primitive_sources"] == ((0, 1, 0), (0, 1, 1), (0, 1, 3), (1, 0, 0))
    assert mesh.primitives[1].triangles.tolist() == [[0, 1, 2], [1, 3, 2]]
    assert mesh.primitives[2].triangles.tolist() == [[1, 2, 0], [2, 3, 0]]
    np.testing.assert_allclose(mesh.uvs[:3], 0.5)
    np.testing.assert_array_equal(mesh.uvs[3:], 0)  # filled for primitives without TEXCOORD_0
    np.testing.assert_array_equal(mesh.colors[:3], [[1, 0, 0, 1]] * 3)
    np.testing.assert_array_equal(mesh.colors[3:], 1)
    assert mesh.palette_joints.tolist() == [0, 1]  # one rigid entry per mesh node
    _, verts, _ = evaluate_numpy(model, None, 0.0)
    np.testing.assert_allclose(verts[:3, 2], 1)
    np.testing.assert_allclose(verts[11:, 2], 10)


def test_materials_textures_matrix_names(tmp_path):
    b = Builder()
    png = b"\x89PNG\r\n\x1a\nfake"
    b.doc["images"] = [{"bufferView": b.view(png), "mimeType": "image/png", "name": "skin"},
                       {"uri": "data:image/jpeg;base64," + base64.b64encode(b"\xff\xd8\xffjpg").decode()},
                       {"uri": "tex/wood%20grain.png"}]
    b.doc["textures"] = [{"source": 0}, {"source": 1}, {"source": 2}]
    b.doc["materials"] = [{"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [1, 0, 0, 0.5],
                                                                    "baseColorTexture": {"index": i}},
                           "doubleSided": True} for i in range(3)] + [{}]
    prims = [dict(b.triangle(), material=i) for i in range(4)]
    m = np.eye(4)
    m[:3, 3] = [1, 2, 3]
    m[:3, :3] *= 2
    b.node(mesh=b.mesh(prims), matrix=m.T.reshape(-1).tolist())
    b.animation([(0, "translation", [0.0], [[0, 0, 0]], "LINEAR"), (0, "weights", [0.0], [0.5], "LINEAR")],
                name="dup")
    b.animation([(0, "scale", [0.0, 1.0], [[1, 1, 1], [3, 3, 3]], "LINEAR")], name="dup")
    b.animation([(0, "scale", [0.0, 1.0], [[1, 1, 1], [3, 3, 3]], "LINEAR")])
    with pytest.warns(FormatWarning, match=r"channels\[1\]: a weights channel for node 0, which has no morph"):
        model = oslecs.load(b.write(tmp_path))
    mats = [p.material for p in model.mesh.primitives]
    assert mats[0].name == "red" and mats[0].base_color == (1.0, 0.0, 0.0, 0.5) and mats[0].double_sided
    assert mats[0].texture.name == "skin" and mats[0].texture.data == png and mats[0].texture.mime_type == "image/png"
    assert mats[1].texture.data == b"\xff\xd8\xffjpg" and mats[1].texture.mime_type == "image/jpeg"
    assert mats[2].texture.data is None and mats[2].texture.path == str(tmp_path / "tex" / "wood grain.png")
    assert mats[3].name == "material_3" and mats[3].base_color == (1, 1, 1, 1) and mats[3].texture is None
    sk = model.skeleton
    np.testing.assert_allclose(sk.rest_translation[0], [1, 2, 3])
    np.testing.assert_allclose(sk.rest_scale[0], [2, 2, 2])
    assert list(model.clips) == ["dup", "dup_1", "animation_2"]
    assert model.clips["dup"].track(0, 0) is not None and not model.clips["dup"].morph  # weights channel ignored


# ------------------------------------------------------------------------------ malformed input
def _minimal(b=None):
    b = b or Builder()
    b.node(mesh=b.mesh([b.triangle()]))
    return b


def expect_error(path, *fragments, loader=oslecs.load):
    with pytest.raises(FormatError) as info:
        loader(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return info.value


def test_truncated_glb(tmp_path):
    path = _minimal().write(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    expect_error(path, "truncated", "GLB header")


def test_truncated_glb_chunk(tmp_path):
    path = _minimal().write(tmp_path)
    data = bytearray(path.read_bytes())
    cut = len(data) - 20
    struct.pack_into("<I", data, 8, cut)  # a consistent header, but the BIN chunk is cut
    path.write_bytes(bytes(data[:cut]))
    expect_error(path, "GLB chunk 1", "truncated")


def test_bad_magic_and_version(tmp_path):
    path = _minimal().write(tmp_path)
    data = bytearray(path.read_bytes())
    bad = tmp_path / "magic.glb"
    bad.write_bytes(b"gLTF" + bytes(data[4:]))
    expect_error(bad, "bad magic", "GLB header")
    struct.pack_into("<I", data, 4, 1)
    path.write_bytes(bytes(data))
    expect_error(path, "GLB version 1", "GLB header")


def test_json_syntax_error(tmp_path):
    path = tmp_path / "broken.gltf"
    path.write_text('{\n  "asset": {"version": "2.0"},\n  "nodes": [ {"name": "a"}, ]\n}\n')
    err = expect_error(path, "JSON syntax error", "line 3")
    assert err.line == 3


def test_gltf_version_1(tmp_path):
    path = tmp_path / "old.gltf"
    path.write_text('{"asset": {"version": "1.0"}}')
    expect_error(path, "asset.version", "1.0")


def test_accessor_past_its_buffer_view(tmp_path):
    b = _minimal()
    b.doc["accessors"][0]["count"] = 4  # 4 x 12 bytes in a 36-byte view
    expect_error(b.write(tmp_path), "accessors[0]", "count 4", "needs 48 bytes", "has only 36")


def test_buffer_view_past_its_buffer(tmp_path):
    b = _minimal()
    b.doc["bufferViews"][0]["byteLength"] = 4000
    expect_error(b.write(tmp_path), "bufferViews[0]", "runs past")


def test_huge_count_fails_fast(tmp_path):
    b = _minimal()
    b.doc["accessors"][0]["count"] = 10 ** 12
    path = b.write(tmp_path)
    expect_error(path, "accessors[0]", "count 1000000000000")  # checked before any allocation
    b.doc["accessors"][0].pop("bufferView")
    expect_error(b.write(tmp_path, "nobv"), "accessors[0]", "implausibly large")


def test_joint_index_past_the_skin(tmp_path):
    b = Builder()
    _skinned_leg(b)
    joints = b.doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"]
    view = b.doc["bufferViews"][b.doc["accessors"][joints]["bufferView"]]
    b.bin[view["byteOffset"] + 8] = 40  # third vertex, first influence (weight 1)
    expect_error(b.write(tmp_path), "meshes[0].primitives[0].attributes.JOINTS_0", "joint 40 past the skin's 2 joints")


def test_index_past_vertex_count(tmp_path):
    b = _minimal()
    b.doc["meshes"][0]["primitives"][0]["indices"] = b.add([0, 1, 7], "SCALAR", 5125)
    expect_error(b.write(tmp_path), "meshes[0].primitives[0].indices", "index 7 past the primitive's 3 vertices")


def test_node_cycle(tmp_path):
    b = Builder()
    b.node(name="root")
    b.node(children=[3])
    b.node()
    b.node(children=[1])
    expect_error(b.write(tmp_path), "nodes[3].children", "cycle: 1 -> 3 -> 1")


def test_node_with_two_parents(tmp_path):
    b = Builder()
    b.node(children=[2])
    b.node(children=[2])
    b.node()
    expect_error(b.write(tmp_path), "nodes[1].children", "node 2 is a child of both node 0 and node 1")


def test_child_index_out_of_range(tmp_path):
    b = Builder()
    b.node(children=[5])
    expect_error(b.write(tmp_path), "nodes[0].children", "5", "out of range")


def test_nan_animation_key(tmp_path):
    b = Builder()
    b.node()
    b.animation([(0, "translation", [0.0, 1.0], [[0, 0, 0], [np.nan, 0, 0]], "LINEAR")])
    expect_error(b.write(tmp_path), "animations[0].samplers[0]", "not finite")
    b.doc["animations"][0]["samplers"][0]["input"] = b.add([0.0, np.nan], "SCALAR")
    expect_error(b.write(tmp_path, "t"), "animations[0].samplers[0]", "nan")


def test_decreasing_key_times(tmp_path):
    b = Builder()
    b.node()
    b.node()
    b.animation([(1, "scale", [0.0, 1.0], [[1, 1, 1]] * 2, "LINEAR"),
                 (0, "scale", [0.0, 1.0, 0.5], [[1, 1, 1]] * 3, "STEP")])
    expect_error(b.write(tmp_path), "animations[0].samplers[1]", "must increase", "key 2 (0.5) follows key 1 (1)")


def test_cubicspline_output_count(tmp_path):
    b = Builder()
    b.node()
    b.animation([(0, "translation", [0.0, 1.0], [[0, 0, 0]] * 2, "CUBICSPLINE")])
    expect_error(b.write(tmp_path), "animations[0].samplers[0]", "CUBICSPLINE needs 6")


def test_unknown_component_and_type(tmp_path):
    b = _minimal()
    b.doc["accessors"][0]["componentType"] = 5124
    expect_error(b.write(tmp_path), "accessors[0].componentType", "5124")
    b.doc["accessors"][0]["componentType"] = 5126
    b.doc["accessors"][0]["type"] = "VEC5"
    expect_error(b.write(tmp_path, "t"), "accessors[0].type", "VEC5")


def test_missing_external_bin(tmp_path):
    path = _minimal().write(tmp_path, kind="bin")
    (tmp_path / "model data.bin").unlink()
    expect_error(path, "buffers[0].uri", str(tmp_path / "model data.bin"), "not found")


def test_short_buffer_data(tmp_path):
    path = _minimal().write(tmp_path, kind="bin")
    bin_path = tmp_path / "model data.bin"
    bin_path.write_bytes(bin_path.read_bytes()[:10])
    expect_error(path, "buffers[0]", "holds only 10 bytes")


def test_empty_file_and_directory(tmp_path):
    empty = tmp_path / "empty.glb"
    empty.write_bytes(b"")
    expect_error(empty, "empty")
    expect_error(empty, "empty", loader=gltf.load)
    folder = tmp_path / "folder.gltf"
    folder.mkdir()
    expect_error(folder, "directory")
    expect_error(folder, "directory", loader=gltf.load)


def test_unknown_option():
    with pytest.raises(oslecs.ApiError, match="colour"):
        gltf.load("whatever.glb", colour=1)


def test_lines_only_model_warns_and_loads(tmp_path):
    b = Builder()
    lines = {"attributes": {"POSITION": b.add([[0, 0, 0], [1, 0, 0]], "VEC3")}, "mode": 1}
    b.node(mesh=b.mesh([lines]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = oslecs.load(b.write(tmp_path))
    assert any(issubclass(w.category, FormatWarning) and "lines" in str(w.message) for w in caught)
    assert model.mesh.num_vertices == 0 and model.skeleton.num_joints == 1


def _leaves(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, prefix + (k,))
    elif isinstance(obj, list) and obj and isinstance(obj[0], (dict, list)):
        for i, v in enumerate(obj):
            yield from _leaves(v, prefix + (i,))
    if prefix:
        yield prefix


def test_wrong_json_types_give_format_errors(tmp_path):
    """Every member of a small skinned, animated file replaced by a wrong value: a model or a
    FormatError from a specific check, never another exception."""
    b = Builder()
    _skinned_leg(b)
    b.animation([(2, "rotation", [0.0, 1.0], [[0, 0, 0, 1]] * 2, "LINEAR")])
    b.doc["materials"] = [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1]}}]
    b.doc["meshes"][0]["primitives"][0]["material"] = 0
    base = json.loads(json.dumps(b.doc))
    n = 0
    for where in _leaves(base):
        for bad in ("x", -1, 10 ** 9, None, {}, [], [1, "x"], 2.5):
            b.doc = json.loads(json.dumps(base))
            target = b.doc
            for k in where[:-1]:
                target = target[k]
            target[where[-1]] = bad
            path = b.write(tmp_path, f"fuzz{n}")
            n += 1
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    oslecs.load(path)
            except FormatError as e:
                assert str(path) in str(e)
                # a specific check caught it (with a JSON path), not the loader's catch-all
                assert "malformed glTF document" not in str(e), (where, bad, str(e))
    assert n > 300


def test_nodes_named_like_bones_do_not_shadow_the_bones():
    robot = oslecs.load(asset("gltf/quaternius/robot.glb"))
    sk = robot.skeleton
    bones = set(robot.mesh.palette_joints.tolist())
    for name in ("Shoulder.R", "Torso", "Head", "Foot.L"):
        assert sk.index(name) in bones  # the name finds the skin joint
    renamed = [n for n in sk.names if "@node" in n]
    assert len(renamed) == 8 and all(sk.index(n) not in bones for n in renamed)


def test_optional_libraries_are_imported_only_when_asked_for():
    """``pip install oslecs`` has no pygltflib or matplotlib: loading and animating need neither."""
    path = asset("gltf/khronos/CesiumMan.glb")
    code = ("import sys, oslecs; m = oslecs.load(sys.argv[1]); w = oslecs.World();"
            " w.spawn(m, 2, clip=next(iter(m.clips))); w.step(0.1);"
            " bad = [k for k in sys.modules if k.split('.')[0] in ('pygltflib', 'matplotlib')];"
            " print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=600,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_pygltflib_reader_without_pygltflib_says_how_to_get_it(monkeypatch):
    path = asset("gltf/khronos/CesiumMan.glb")
    monkeypatch.setitem(sys.modules, "pygltflib", None)  # as if not installed: importing it fails
    with pytest.raises(oslecs.ApiError, match=r'pip install "oslecs\[pygltflib\]"'):
        oslecs.load(path, reader="pygltflib")

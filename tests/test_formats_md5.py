"""Tests of the MD5 loader: assimp reference numbers, parser edge cases, then every malformed input."""

from __future__ import annotations

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, FormatError
from oslecs.formats import md5
from oslecs.model import COMPONENT_BITS, ROTATION, TRANSLATION
from oslecs.transforms import quat_normalize, quat_to_matrix
from tests.npref import evaluate_numpy
from tests.shared import EVALUATORS, asset, reference, reference_files

TOL = 1e-3  # file units (Bob is about 67 units tall; the reference is assimp's float32)


def _key_at(clip, joint, channel, frame):
    times, values, _ = clip.track(joint, channel)
    return np.asarray(values[min(frame, len(times) - 1)], dtype=np.float64)


def check_md5_against_reference(relpath, evaluate):
    """Compare a loaded md5mesh (and its anims) with the assimp reference, through ``evaluate``.

    ``evaluate(model, clip_name, t)`` returns ``(world (J, 4, 4), vertices (V, 3), ...)``, the
    vertices in the model's concatenated primitive order; ``clip_name`` None is the rest pose.
    """
    model = oslecs.load(asset(relpath))
    ref = reference(relpath)
    sk = model.skeleton
    assert list(sk.names) == [j["name"] for j in ref["joints"]]
    assert list(sk.parents) == [-1 if j["parent_index"] is None else j["parent_index"] for j in ref["joints"]]

    prims = model.mesh.primitives
    assert len(prims) == len(ref["meshes"])
    assert model.metadata["mesh_blocks"] == tuple(m["md5_mesh_block"] for m in ref["meshes"])
    bind = ref["bind_pose"]
    for prim, mref, verts in zip(prims, ref["meshes"], bind["vertices"]):
        assert prim.vertex_count == mref["md5_vertex_count"] == len(verts)
        assert len(prim.triangles) == mref["triangles"]
        assert prim.material.name == (mref["md5_shader"] or prim.name)
        got = model.mesh.positions[prim.vertex_start:prim.vertex_start + prim.vertex_count]
        np.testing.assert_allclose(got, verts, atol=TOL, err_msg=f"bind vertices of mesh {mref['index']}")
    bind_verts = np.concatenate([np.reshape(v, (-1, 3)) for v in bind["vertices"]])
    bind_world = np.array(bind["joint_world_matrix"])
    np.testing.assert_allclose(np.linalg.inv(sk.inverse_bind.astype(float)), bind_world, atol=TOL)
    np.testing.assert_allclose(sk.rest_world, bind_world, atol=TOL)

    world, verts = evaluate(model, None, 0.0)[:2]
    np.testing.assert_allclose(world, bind_world, atol=TOL, err_msg="rest joint matrices")
    np.testing.assert_allclose(world[:, :3, 3], bind["joint_world_position"], atol=TOL)
    np.testing.assert_allclose(verts, bind_verts, atol=TOL, err_msg="skinning the rest pose")

    assert len(model.clips) == len(ref["animations"])
    for name, aref in zip(model.clips, ref["animations"]):
        clip = model.clips[name]
        rate = model.metadata["frame_rate"][name]
        assert rate == aref["ticks_per_second"]
        assert clip.frame_count == aref["keys_per_channel"]
        assert clip.duration == pytest.approx(aref["duration_ticks"] / rate)
        for sample in aref["samples"]:
            frame = sample["frame"]
            t = frame / rate
            assert t == pytest.approx(sample["time"])
            for j, jname in enumerate(sk.names):
                key = sample["assimp_keys"][jname]
                np.testing.assert_allclose(_key_at(clip, j, TRANSLATION, frame), key["position"], atol=TOL)
                w, x, y, z = key["rotation_wxyz"]
                want = quat_normalize([x, y, z, w])
                got = _key_at(clip, j, ROTATION, frame)
                assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-5, (name, frame, jname)
            world, verts = evaluate(model, name, t)[:2]
            where = f"clip {name!r} frame {frame}"
            np.testing.assert_allclose(world, sample["joint_world_matrix_numpy"], atol=TOL, err_msg=where)
            np.testing.assert_allclose(world[:, :3, 3], sample["joint_world_position_numpy"], atol=TOL, err_msg=where)
            lbs = np.concatenate([np.reshape(v, (-1, 3)) for v in sample["vertices_numpy_lbs"]])
            np.testing.assert_allclose(verts, lbs, atol=TOL, err_msg=where)
    return model


# --- reference tests ---------------------------------------------------------------------------




@EVALUATORS
@pytest.mark.parametrize("relpath", reference_files("md5"))
def test_every_referenced_file(relpath, evaluate):
    """Every MD5 file the shared reference's index lists (a file added there is covered here)."""
    check_md5_against_reference(relpath, evaluate)


@EVALUATORS
def test_bob_against_reference(evaluate):
    model = check_md5_against_reference("md5/bob/Bob.md5mesh", evaluate)
    assert list(model.clips) == ["Bob"]


@EVALUATORS
def test_simplecube_against_reference(evaluate):
    model = check_md5_against_reference("md5/simplecube/SimpleCube.md5mesh", evaluate)
    assert not model.clips


def _weight_spread(path):
    """Per mesh block, the largest coordinate difference between a weight's point and its vertex."""
    mf = md5.parse_mesh(path)
    q = md5.md5_quaternion(mf.orientations)
    rot = quat_to_matrix(q)
    spreads = []
    for b in mf.meshes:
        points = mf.positions[b.weight_joint] + np.einsum("wij,wj->wi", rot[b.weight_joint], b.weight_pos)
        worst = 0.0
        for s, c in zip(b.weight_start, b.weight_count):
            p, w = points[s:s + c], b.weight_bias[s:s + c]
            worst = max(worst, float(np.abs(p - w @ p).max()))
        spreads.append(worst)
    return spreads


@pytest.mark.parametrize("relpath, limit", [("md5/bob/Bob.md5mesh", 3e-4), ("md5/simplecube/SimpleCube.md5mesh", 2e-5)])
def test_weight_spread(relpath, limit):
    spreads = _weight_spread(asset(relpath))
    ref = reference(relpath)
    assert max(spreads) < limit
    for got, mref in zip([s for s, b in zip(spreads, md5.parse_mesh(asset(relpath)).meshes) if len(b.uvs)],
                         ref["meshes"]):
        assert got <= mref["bind_weight_spread_max_abs"] * 1.5 + 1e-5


def test_bob_details():
    path = asset("md5/bob/Bob.md5mesh")
    model = oslecs.load(path)
    assert model.name == "Bob" and model.units == "file units" and model.up_axis == "+Z"
    assert model.source == str(path) and model.metadata["format"] == "md5"
    assert model.skeleton.num_joints == 33 and model.mesh.num_vertices == 875 and model.mesh.num_triangles == 1027
    clip = model.clips["Bob"]
    assert clip.frame_count == 140 and clip.duration == pytest.approx(139 / 24)
    assert list(clip.component_flags) == [63] * 33
    bounds = model.metadata["bounds"]["Bob"]
    assert bounds.shape == (140, 2, 3) and bounds.dtype == np.float32
    np.testing.assert_allclose(bounds[0], [[-16.340680, -13.251548, -0.285210], [16.321431, 70.077741, 66.474757]])
    assert model.metadata["frame_rate"]["Bob"] == 24
    names = [p.name for p in model.mesh.primitives]
    assert names == ["guard1_body.png", "guard1_face.png", "guard1_helmet.png", "iron_grill.png", "round_grill.png",
                     "guard1_body.png"]
    for prim in model.mesh.primitives:
        assert prim.material.texture is not None and prim.material.texture.path == str(path.parent / prim.name)
        assert prim.material.texture.mime_type == "image/png"
    assert model.mesh.primitives[0].material is model.mesh.primitives[5].material
    np.testing.assert_allclose(model.mesh.influence_weights.sum(axis=1), 1, atol=1e-5)
    assert model.mesh.uvs.shape == (875, 2)
    np.testing.assert_allclose(model.mesh.uvs[0], [0.394531, 0.513672])


def test_simplecube_normals_point_outwards():
    model = oslecs.load(asset("md5/simplecube/SimpleCube.md5mesh"))
    mesh = model.mesh
    prim = mesh.primitives[0]
    assert prim.name == "mesh_0" and prim.material.name == "mesh_0" and prim.material.texture is None
    centre = mesh.positions.mean(axis=0)
    outward = mesh.positions - centre
    assert np.all(np.sum(mesh.normals * outward, axis=1) > 0)
    # face normals from the (reversed) winding point outwards too
    p = mesh.positions[prim.triangles]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.sum(face * (p.mean(axis=1) - centre), axis=1) > 0)
    assert prim.triangles[0].tolist() == [2, 0, 1]  # file: tri 0 2 1 0


# --- small inline files ------------------------------------------------------------------------

MESH = """MD5Version 10
commandline "test"

numJoints 2
numMeshes 1

joints {
\t"root" -1 ( 0 0 0 ) ( 0 0 0 )
\t"child" 0 ( 0 0 10 ) ( 0 0 0 )
}

mesh {
\tshader "skin"
\tnumverts 3
\tvert 0 ( 0 0 ) 0 1
\tvert 1 ( 1 0 ) 1 1
\tvert 2 ( 0 1 ) 2 2
\tnumtris 1
\ttri 0 0 1 2
\tnumweights 4
\tweight 0 0 1 ( 1 0 0 )
\tweight 1 0 1 ( 0 1 0 )
\tweight 2 1 0.5 ( 0 0 1 )
\tweight 3 1 0.5 ( 0 0 1 )
}
"""

ANIM = """MD5Version 10
commandline ""

numFrames 3
numJoints 2
frameRate 24
numAnimatedComponents 5

hierarchy {
\t"root" -1 7 0
\t"child" 0 24 3
}

bounds {
\t( -1 -1 -1 ) ( 1 1 1 )
\t( -1 -1 -1 ) ( 1 1 1 )
\t( -1 -1 -1 ) ( 1 1 1 )
}

baseframe {
\t( 0 0 0 ) ( 0 0 0 )
\t( 0 0 10 ) ( 0 0 0.5 )
}

frame 0 {
\t0 0 0 0 0
}

frame 1 {
\t1 2 3 0.1 0.2
}

frame 2 {
\t2 4 6 0.3 -0.2
}
"""


def write(folder, name, text):
    path = folder / name
    path.write_text(text)
    return path


def line_of(text, needle):
    """1-based line of the first line holding ``needle``."""
    for n, row in enumerate(text.split("\n"), 1):
        if needle in row:
            return n
    raise AssertionError(f"{needle!r} not in the text")


def test_small_mesh(tmp_path):
    model = md5.load(write(tmp_path, "t.md5mesh", MESH))
    assert model.skeleton.names == ("root", "child") and not model.clips
    np.testing.assert_allclose(model.mesh.positions, [[1, 0, 0], [0, 1, 0], [0, 0, 11]], atol=1e-6)
    assert model.mesh.primitives[0].triangles.tolist() == [[0, 2, 1]]
    assert model.mesh.max_influences == 2
    np.testing.assert_allclose(model.mesh.influence_weights, [[1, 0], [1, 0], [0.5, 0.5]])
    assert model.metadata["commandline"] == "test"
    np.testing.assert_allclose(model.skeleton.rest_translation, [[0, 0, 0], [0, 0, 10]], atol=1e-6)


def test_comments_and_layout(tmp_path):
    text = MESH.replace('commandline "test"', 'commandline "mesh a//b /* c */" // a comment')
    text = text.replace("numJoints 2", "/* block\ncomment */ numJoints 2 /* inline */")
    text = text.replace("\tvert 1 ( 1 0 ) 1 1", "\tvert 1(1 0)1 1 // squeezed")
    text = text.replace("mesh {", "// mesh {\nmesh{")
    model = md5.load(write(tmp_path, "t.md5mesh", text.replace("\n", "\r\n")))
    assert model.metadata["commandline"] == "mesh a//b /* c */"
    np.testing.assert_allclose(model.mesh.positions[1], [0, 1, 0], atol=1e-6)


def test_empty_mesh_blocks_are_skipped(tmp_path):
    empty = 'mesh {\n\tshader "nothing"\n\tnumverts 0\n\tnumtris 0\n\tnumweights 0\n}\n'
    no_tris = 'mesh {\n\tshader "points"\n\tnumverts 1\n\tvert 0 ( 0 0 ) 0 1\n\tnumtris 0\n\tnumweights 1\n' \
              '\tweight 0 0 1 ( 0 0 0 )\n}\n'
    text = MESH.replace("numMeshes 1", "numMeshes 3").replace("mesh {", empty + no_tris + "mesh {", 1)
    model = md5.load(write(tmp_path, "t.md5mesh", text))
    assert [p.name for p in model.mesh.primitives] == ["skin"]
    assert model.metadata["mesh_blocks"] == (2,)
    assert model.mesh.num_vertices == 3


def test_only_empty_mesh_blocks_give_bone_mesh(tmp_path):
    text = MESH[:MESH.index("mesh {")].replace("numMeshes 1", "numMeshes 0")
    model = md5.load(write(tmp_path, "t.md5mesh", text))
    assert model.mesh.num_vertices > 0 and model.metadata["mesh_blocks"] == ()


def test_vertex_with_five_weights(tmp_path):
    weights = "".join(f"\tweight {2 + k} {k % 2} 0.2 ( {k} 0 0 )\n" for k in range(5))
    text = MESH.replace("vert 2 ( 0 1 ) 2 2", "vert 2 ( 0 1 ) 2 5").replace("numweights 4", "numweights 7")
    text = text.replace("\tweight 2 1 0.5 ( 0 0 1 )\n\tweight 3 1 0.5 ( 0 0 1 )\n", weights)
    model = md5.load(write(tmp_path, "t.md5mesh", text))
    mesh = model.mesh
    assert mesh.max_influences == 5
    np.testing.assert_allclose(mesh.influence_weights[2], [0.2] * 5, atol=1e-6)
    np.testing.assert_allclose(mesh.influence_weights[0], [1, 0, 0, 0, 0])
    assert mesh.influence_joints[2].tolist() == [0, 1, 0, 1, 0]
    # weights at x = 0..4 on joints 0 (origin) and 1 (z = 10): mean x = 2, mean z = 4
    np.testing.assert_allclose(mesh.positions[2], [2, 0, 4], atol=1e-5)
    _, verts, _ = evaluate_numpy(model, None, 0.0)
    np.testing.assert_allclose(verts, mesh.positions, atol=1e-5)


def _w(x, y, z):
    return -np.sqrt(max(0.0, 1 - x * x - y * y - z * z))


def test_anim_partial_flags(tmp_path):
    write(tmp_path, "t.md5mesh", MESH)
    anim = write(tmp_path, "t.md5anim", ANIM)
    model = md5.load(tmp_path / "t.md5mesh")
    clip = model.clips["t"]
    assert list(clip.component_flags) == [7, 24]
    assert clip.frame_count == 3 and clip.duration == pytest.approx(2 / 24)
    times, values, _ = clip.track(0, TRANSLATION)
    np.testing.assert_allclose(times, [0, 1 / 24, 2 / 24], rtol=1e-6)
    np.testing.assert_allclose(values, [[0, 0, 0], [1, 2, 3], [2, 4, 6]])
    times, values, _ = clip.track(0, ROTATION)
    assert len(times) == 1 and np.allclose(values, [[0, 0, 0, -1]])
    times, values, _ = clip.track(1, TRANSLATION)
    assert len(times) == 1 and np.allclose(values, [[0, 0, 10]])
    times, values, _ = clip.track(1, ROTATION)
    want = [[0, 0, 0.5, _w(0, 0, 0.5)], [0.1, 0.2, 0.5, _w(0.1, 0.2, 0.5)], [0.3, -0.2, 0.5, _w(0.3, -0.2, 0.5)]]
    np.testing.assert_allclose(values, want, atol=1e-6)
    assert model.metadata["bounds"]["t"].shape == (3, 2, 3)
    assert model.metadata["anim_files"]["t"] == str(anim)
    assert clip.component_flags[1] & COMPONENT_BITS[TRANSLATION] == 0


def test_anim_alone_is_skeleton_only(tmp_path):
    path = write(tmp_path, "walk.md5anim", ANIM)
    model = oslecs.load(path)
    assert model.name == "walk" and list(model.clips) == ["walk"] and model.up_axis == "+Z"
    sk = model.skeleton
    np.testing.assert_allclose(sk.rest_translation, [[0, 0, 0], [0, 0, 10]])
    np.testing.assert_allclose(sk.rest_rotation[1], quat_normalize([0, 0, 0.5, _w(0, 0, 0.5)]), atol=1e-6)
    assert model.mesh.num_vertices > 0 and model.mesh.primitives[0].name == "bones"
    assert model.metadata["frame_rate"]["walk"] == 24
    write(tmp_path, "run.md5anim", ANIM.replace("frameRate 24", "frameRate 30"))
    model = oslecs.load(path, anims=["run.md5anim", path])
    assert list(model.clips) == ["walk", "run"] and model.metadata["frame_rate"]["run"] == 30
    write(tmp_path, "odd.md5anim", ANIM.replace('"child"', '"other"'))
    with pytest.raises(FormatError, match="'other'"):
        oslecs.load(path, anims=["odd.md5anim"])


def test_anim_discovery_and_explicit(tmp_path):
    mesh = write(tmp_path, "Hero.md5mesh", MESH)
    for name in ["hero.md5anim", "Hero_walk.md5anim", "hero-run.md5anim", "HERO.idle.md5anim", "heroic.md5anim",
                 "other.md5anim", "Hero_walk.txt"]:
        write(tmp_path, name, ANIM)
    (tmp_path / "Hero_dir.md5anim").mkdir()
    model = oslecs.load(mesh)
    assert list(model.clips) == ["hero", "hero-run", "HERO.idle", "Hero_walk"]
    assert list(oslecs.load(mesh, anims=()).clips) == []
    assert list(oslecs.load(mesh, anims=tmp_path / "other.md5anim").clips) == ["other"]
    assert list(oslecs.load(mesh, anims=[str(tmp_path / "heroic.md5anim"), "other.md5anim"]).clips) == \
        ["heroic", "other"]
    with pytest.raises(ApiError):
        oslecs.load(mesh, anims=[tmp_path / "other.md5anim", tmp_path / "other.md5anim"])
    with pytest.raises(ApiError):
        oslecs.load(mesh, anims=5)
    with pytest.raises(ApiError):
        oslecs.load(mesh, colour="red")


def test_texture_lookup(tmp_path):
    (tmp_path / "skin.tga").write_bytes(b"x")
    model = md5.load(write(tmp_path, "t.md5mesh", MESH.replace('"skin"', '"models/characters/skin"')))
    prim = model.mesh.primitives[0]
    assert prim.name == "skin" and prim.material.name == "models/characters/skin"
    assert prim.material.texture.path == str(tmp_path / "skin.tga")
    model = md5.load(write(tmp_path, "u.md5mesh", MESH.replace('"skin"', '"missing.png"')))
    assert model.mesh.primitives[0].material.texture is None


# --- malformed input ---------------------------------------------------------------------------

# (id, file, old, new, needle of the line the error is on (None: last line), words in the message)
MALFORMED = [
    ("version", "mesh", "MD5Version 10", "MD5Version 11", "MD5Version", ["11", "10"]),
    ("no-version", "mesh", "MD5Version 10", "numJoints 2", "numJoints 2", ["MD5Version"]),
    ("version-word", "mesh", "MD5Version 10", "MD5Version ten", "MD5Version", ["'ten'", "integer"]),
    ("num-joints", "mesh", "numJoints 2", "numJoints 3", "numJoints", ["numJoints is 3", "2 joints"]),
    ("num-meshes", "mesh", "numMeshes 1", "numMeshes 2", "numMeshes", ["numMeshes is 2", "1 'mesh'"]),
    ("numverts-huge", "mesh", "numverts 3", "numverts 1000000000000", "numverts", ["1000000000000", "3 'vert'"]),
    ("numtris", "mesh", "numtris 1", "numtris 2", "numtris", ["numtris is 2", "1 'tri'"]),
    ("numweights", "mesh", "numweights 4", "numweights 5", "numweights", ["numweights is 5", "4 'weight'"]),
    ("no-numverts", "mesh", "\tnumverts 3\n", "", "mesh {", ["numverts"]),
    ("weight-joint", "mesh", "weight 2 1 0.5", "weight 2 5 0.5", "weight 2 5", ["joint 5", "2 joints"]),
    ("tri-vertex", "mesh", "tri 0 0 1 2", "tri 0 0 1 7", "tri 0", ["tri 0", "3 vertices"]),
    ("tri-negative", "mesh", "tri 0 0 1 2", "tri 0 0 -1 2", "tri 0", ["tri 0", "3 vertices"]),
    ("vert-weights", "mesh", "vert 2 ( 0 1 ) 2 2", "vert 2 ( 0 1 ) 3 2", "vert 2", ["vert 2", "4 weights"]),
    ("vert-no-weights", "mesh", "vert 2 ( 0 1 ) 2 2", "vert 2 ( 0 1 ) 2 0", "vert 2", ["weightCount", "at least 1"]),
    ("vert-order", "mesh", "vert 1 ( 1 0 )", "vert 5 ( 1 0 )", "vert 5", ["vert 5", "expected vert 1"]),
    ("weight-order", "mesh", "weight 1 0 1", "weight 0 0 1", "weight 0 0 1 ( 0", ["expected weight 1"]),
    ("negative-bias", "mesh", "weight 2 1 0.5", "weight 2 1 -0.5", "weight 2", ["-0.5", ">= 0"]),
    ("zero-bias", "mesh", "weight 0 0 1 (", "weight 0 0 0 (", "vert 0", ["vert 0", "summing to 0"]),
    ("huge-index", "mesh", "vert 2 ( 0 1 ) 2 2", "vert 2 ( 0 1 ) 2 99999999999999999999", "vert 2",
     ["weightCount of vert 2", "between"]),
    ("huge-tri", "mesh", "tri 0 0 1 2", "tri 0 0 1 -99999999999999999999", "tri 0", ["vertex 2 of tri 0", "between"]),
    ("parent-self", "mesh", '"child" 0', '"child" 1', '"child"', ["parent 1", "before"]),
    ("parent-range", "mesh", '"child" 0', '"child" 7', '"child"', ["parent 7", "outside"]),
    ("parent-low", "mesh", '"child" 0', '"child" -2', '"child"', ["parent -2", "outside"]),
    ("parent-cycle", "mesh", '"root" -1', '"root" 1', '"root"', ["cycle", "'root'", "'child'"]),
    ("non-numeric", "mesh", "( 0 0 10 )", "( 0 zz 10 )", '"child"', ["'zz'", "number"]),
    ("nan", "mesh", "weight 1 0 1 ( 0 1 0 )", "weight 1 0 1 ( 0 nan 0 )", "weight 1", ["'nan'", "finite"]),
    ("inf", "mesh", "( 0 0 10 )", "( 0 0 1e999 )", '"child"', ["1e999", "finite"]),
    ("paren", "mesh", "( 0 0 10 )", "( 0 0 10", '"child"', ["')'"]),
    ("unknown-key", "mesh", "numMeshes 1", "numMeshes 1\nbogus 3", "bogus", ["'bogus'", "expected"]),
    ("unknown-mesh-key", "mesh", '\tshader "skin"', '\tcolour "skin"', "colour", ["'colour'", "numverts"]),
    ("twice", "mesh", "numMeshes 1", "numMeshes 1\nnumMeshes  1", "numMeshes  1", ["twice", "line 5"]),
    ("no-joints", "mesh", "joints {", "jointz {", "jointz", ["'jointz'"]),
    ("string", "mesh", '"child"', "child", "child", ["quoted string"]),
    ("open-string", "mesh", '"child"', '"child', '"child', ["unterminated"]),
    ("open-comment", "mesh", "numMeshes 1", "numMeshes 1 /* never closed", None, ["never closed"]),
    ("eof-in-mesh", "mesh", "\tweight 3 1 0.5 ( 0 0 1 )\n}\n", "\tweight 3 1 0.5 ( 0 0 1 )\n", None,
     ["end of file", "'mesh' block"]),
    ("eof-in-joints", "mesh", '\t"child" 0 ( 0 0 10 ) ( 0 0 0 )\n}' + MESH.split("( 0 0 0 )\n}", 1)[1],
     '\t"child" 0 ( 0 0 10 ) ( 0 0', None, ["end of file", "'joints' block"]),
    ("comments-only", "mesh", MESH, "// nothing here\n", None, ["end of file", "MD5Version"]),
    ("num-frames-huge", "anim", "numFrames 3", "numFrames 1000000000000", "numFrames", ["1000000000000", "3"]),
    ("num-frames-zero", "anim", "numFrames 3", "numFrames 0", "numFrames", ["at least 1"]),
    ("anim-joints", "anim", "numJoints 2", "numJoints 3", "numJoints", ["numJoints is 3", "2 joints"]),
    ("frame-order", "anim", "frame 1 {", "frame 2 {", "frame 2 {", ["frame 2", "expected frame 1"]),
    ("frame-missing", "anim", "frame 1 {\n\t1 2 3 0.1 0.2\n}\n\n", "", "frame 2 {", ["expected frame 1"]),
    ("frames-fewer", "anim", "\nframe 2 {\n\t2 4 6 0.3 -0.2\n}\n", "\n", "numFrames", ["numFrames is 3", "2 'frame'"]),
    ("eof-in-hierarchy", "anim", '"child" 0 24 3\n}' + ANIM.split('"child" 0 24 3\n}', 1)[1], '"child" 0 24', None,
     ["end of file", "'hierarchy' block", "startIndex"]),
    ("components-huge", "anim", "numAnimatedComponents 5", "numAnimatedComponents 1000000000000", "frame 0 {",
     ["frame 0 has 5 values", "expected 1000000000000"]),
    ("frame-short", "anim", "1 2 3 0.1 0.2", "1 2 3 0.1", "frame 1 {", ["frame 1 has 4 values", "expected 5"]),
    ("frame-long", "anim", "1 2 3 0.1 0.2", "1 2 3 0.1 0.2 0.3 0.4", "frame 1 {",
     ["frame 1 has 7 values", "expected 5"]),
    ("frame-nan", "anim", "1 2 3 0.1 0.2", "1 2 NaN 0.1 0.2", "1 2 NaN", ["'NaN'", "finite"]),
    ("frame-word", "anim", "1 2 3 0.1 0.2", "1 2 x 0.1 0.2", "1 2 x", ["'x'", "number"]),
    ("frame-eof", "anim", "2 4 6 0.3 -0.2\n}\n", "2 4 6 0.3", None, ["end of file", "frame 2"]),
    ("flags", "anim", '"child" 0 24 3', '"child" 0 64 3', '"child"', ["64", "0..63"]),
    ("start-index", "anim", '"child" 0 24 3', '"child" 0 24 4', '"child"', ["startIndex 4", "5"]),
    ("frame-rate", "anim", "frameRate 24", "frameRate 0", "frameRate", ["frameRate is 0", "from 0.001 to 1000000"]),
    ("no-frame-rate", "anim", "frameRate 24\n", "", None, ["'frameRate'"]),
    ("bounds-count", "anim", "\t( -1 -1 -1 ) ( 1 1 1 )\n}", "}", "numFrames", ["2 entries", "bounds"]),
    ("baseframe-count", "anim", "\t( 0 0 10 ) ( 0 0 0.5 )\n", "", "baseframe", ["1 joints", "expected 2"]),
    ("anim-parent", "anim", '"child" 0 24', '"child" 1 24', '"child"', ["parent 1", "before"]),
    ("anim-version", "anim", "MD5Version 10", "MD5Version 6", "MD5Version", ["6", "10"]),
]


@pytest.mark.parametrize("kind, old, new, needle, words", [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED])
def test_malformed(tmp_path, kind, old, new, needle, words):
    base = MESH if kind == "mesh" else ANIM
    assert old in base
    text = base.replace(old, new, 1)
    path = write(tmp_path, "bad.md5mesh" if kind == "mesh" else "bad.md5anim", text)
    line = len(text.split("\n")) if needle is None else line_of(text, needle)
    with pytest.raises(FormatError) as info:
        oslecs.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line {line}: "), message
    assert info.value.line == line
    for word in words:
        assert word in message, (word, message)


def test_anim_hierarchy_must_match_mesh(tmp_path):
    mesh = write(tmp_path, "t.md5mesh", MESH)
    renamed = write(tmp_path, "t_renamed.md5anim", ANIM.replace('"child"', '"other"'))
    with pytest.raises(FormatError) as info:
        oslecs.load(mesh, anims=[renamed])
    message = str(info.value)
    assert message.startswith(f"{renamed}, line {line_of(ANIM, chr(34) + 'child')}: ")
    assert str(mesh) in message and "'other'" in message and "'child'" in message and "joint 1" in message
    reparented = write(tmp_path, "t_reparented.md5anim", ANIM.replace('"child" 0 24 3', '"child" -1 24 3'))
    with pytest.raises(FormatError, match="parent none"):
        oslecs.load(mesh, anims=[reparented])
    extra = ANIM.replace("numJoints 2", "numJoints 3").replace('"child" 0 24 3', '"child" 0 24 3\n\t"x" 1 0 0')
    extra = extra.replace("( 0 0 10 ) ( 0 0 0.5 )", "( 0 0 10 ) ( 0 0 0.5 )\n\t( 0 0 0 ) ( 0 0 0 )")
    bigger = write(tmp_path, "t_bigger.md5anim", extra)
    with pytest.raises(FormatError) as info:
        oslecs.load(mesh, anims=[bigger])
    assert str(info.value).startswith(f"{bigger}, line {line_of(extra, 'numJoints')}: ")
    assert "3 joints" in str(info.value) and str(mesh) in str(info.value)
    # the default discovery applies the same check
    with pytest.raises(FormatError):
        oslecs.load(mesh)


def test_empty_file_and_directory(tmp_path):
    empty = write(tmp_path, "e.md5mesh", "  \n")
    with pytest.raises(FormatError, match="empty") as info:
        oslecs.load(empty)
    assert str(empty) in str(info.value)
    folder = tmp_path / "d.md5anim"
    folder.mkdir()
    with pytest.raises(FormatError, match="directory") as info:
        oslecs.load(folder)
    assert str(folder) in str(info.value)
    mesh = write(tmp_path, "m.md5mesh", MESH)
    with pytest.raises(FormatError, match="directory"):
        md5.load(mesh, anims=[folder])
    with pytest.raises(FormatError, match="no such file"):
        md5.load(mesh, anims=[tmp_path / "missing.md5anim"])

"""Tests of the BVH loader: third-party reference poses, parser edge cases, malformed input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import oslecs
from oslecs import FormatError, FormatWarning
from oslecs.model import ROTATION, TRANSLATION
from tests.npref import evaluate_numpy
from tests.shared import EVALUATORS, asset, reference, reference_files

BVH_FILES = [
    "bvh/cmu_3dsmax/131_01.bvh",
    "bvh/cmu_3dsmax/131_03.bvh",
    "bvh/cmu_motionbuilder/01_01.bvh",
    "bvh/cmu_motionbuilder/walk.bvh",
    "bvh/cmu_reallusion_cc/002_01.bvh",
    "bvh/cmu_reallusion_cc/002_03.bvh",
    "bvh/cmu_reallusion_cc/005_02.bvh",
    "bvh/misc/Boxing_Toes.bvh",
    "bvh/video2bvh/cxk.bvh",
]
#: Files whose position channels replace the OFFSETs: the reference README says bvhio's samples
#: are the meaningful ones there (three.js adds the channels to the OFFSETs everywhere).
REPLACING_FILES = [
    "bvh/bandai_namco/dataset-1_walk_normal_001.bvh",
    "bvh/perception_neuron/down_1Char00.bvh",
    "bvh/hmr_rigify/result.bvh",
    "bvh/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh",
]
TOLERANCE = 1e-3  # file units, as the reference README recommends


def _load_quiet(path):
    """Load, accepting the FormatWarning of a file that holds more frame lines than it declares."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        return oslecs.load(path)


def check_bvh_against_reference(relpath, evaluate, oracle="three"):
    """Compare a loaded BVH with a reference (``"three"`` or ``"bvhio"``); ``evaluate(model, clip, t)``
    -> (world, ...)."""
    path = asset(relpath)
    ref = reference(relpath)
    model = _load_quiet(path)
    sk = model.skeleton
    joints = ref["joints"]
    assert list(sk.names) == [j["name"] for j in joints]
    assert list(sk.parents) == [-1 if j["parent"] is None else j["parent"] for j in joints]
    np.testing.assert_allclose(sk.rest_translation, [j["offset"] for j in joints], rtol=1e-6, atol=1e-5)
    assert model.metadata["frames"] == ref["frames_read"]["three"]
    assert model.metadata["frame_time"] == pytest.approx(ref["frame_time"]["three"])
    clip = model.clips[path.stem]
    assert clip.frame_count == ref["frames_read"]["three"]
    index = [sk.index(j["name"]) for j in joints]
    frame_time = model.metadata["frame_time"]
    samples = ref[oracle]["samples"]
    if oracle == "three":
        assert any(s["frame"] != int(s["frame"]) for s in samples)  # the fractional ones are there
    for s in samples:
        t = s["frame"] * frame_time
        world = evaluate(model, clip.name, t)[0]
        got = np.asarray(world)[index, :3, 3]
        want = np.asarray(s["world_position"], dtype=np.float64)
        err = np.abs(got - want).max(axis=1)
        worst = int(np.argmax(err))
        assert err[worst] <= TOLERANCE, (
            f"{relpath} frame {s['frame']}: {joints[worst]['name']} is {got[worst]}, reference "
            f"{want[worst]} (|diff| {err[worst]:.2e})")


@EVALUATORS
@pytest.mark.parametrize("relpath", BVH_FILES)
def test_reference(relpath, evaluate):
    check_bvh_against_reference(relpath, evaluate)


@EVALUATORS
@pytest.mark.parametrize("relpath", reference_files("bvh"))
def test_every_referenced_file(relpath, evaluate):
    """Every BVH file the shared reference's index lists (a file added there is covered here): it
    matches the oracle of the reading the loader chose, three.js where the position channels add
    to the OFFSETs, bvhio where they replace them (the two agree on files without such channels)."""
    replace = _load_quiet(asset(relpath)).metadata.get("position_channels") == "replace"
    check_bvh_against_reference(relpath, evaluate, oracle="bvhio" if replace else "three")


@EVALUATORS
@pytest.mark.parametrize("relpath", REPLACING_FILES)
def test_reference_of_files_whose_channels_replace_offsets(relpath, evaluate):
    check_bvh_against_reference(relpath, evaluate, oracle="bvhio")
    assert _load_quiet(asset(relpath)).metadata["position_channels"] == "replace"


def test_position_channels_that_repeat_offsets_replace_them(tmp_path):
    """Inner joints whose channels hold their OFFSET: the channels are the whole translation."""
    text = TWO_JOINTS.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                              "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    m = oslecs.load(write(tmp_path, text + motion([[1, 2, 3, 0, 0, 0, 0, 5, 0, 0, 0, 0],
                                                   [1, 2, 4, 0, 0, 0, 0, 5.1, 0, 0, 0, 0]])))
    assert m.metadata["position_channels"] == "replace"
    clip = m.clips[m.name]
    np.testing.assert_allclose(clip.track(1, TRANSLATION)[1], [[0, 5, 0], [0, 5.1, 0]], atol=1e-6)
    np.testing.assert_allclose(clip.track(0, TRANSLATION)[1], [[1, 2, 3], [1, 2, 4]], atol=1e-6)
    added = oslecs.load(write(tmp_path, TWO_JOINTS + motion([[0.5, 0, 0.2, 0, 0, 0, 0, 0, 0]]), name="add.bvh"))
    assert added.metadata["position_channels"] == "add"  # only the root, and it does not repeat its OFFSET
    np.testing.assert_allclose(added.clips["add"].track(0, TRANSLATION)[1], [[1.5, 2, 3.2]], atol=1e-6)
    walk = [[7, 2.05, -9, 0, 0, 0, 0, 0, 0], [9, 2.0, -12, 0, 0, 0, 0, 0, 0], [11, 2.02, -15, 0, 0, 0, 0, 0, 0]]
    held = oslecs.load(write(tmp_path, TWO_JOINTS + motion(walk), name="held.bvh"))
    assert held.metadata["position_channels"] == "replace"  # x and z travel, y holds the OFFSET's height
    np.testing.assert_allclose(held.clips["held"].track(0, TRANSLATION)[1], np.array(walk)[:, :3], atol=1e-6)


def test_boxing_toes_warns_and_reads_header_count():
    path = asset("bvh/misc/Boxing_Toes.bvh")
    with pytest.warns(FormatWarning, match=r"Boxing_Toes\.bvh.*3069.*3070"):
        model = oslecs.load(path)
    assert model.metadata["frames"] == 3069
    assert model.clips["Boxing_Toes"].frame_count == 3069


def test_load_01_01_2008_names():
    model = oslecs.load(asset("bvh/cmu_motionbuilder/01_01.bvh"))
    assert model.skeleton.num_joints == 38 and model.metadata["frames"] == 2752
    assert "LFingers" in model.skeleton.names


# --------------------------------------------------------------------------- inline files

def write(tmp_path, text, name="test.bvh", newline="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def motion(frames, frame_time="0.1", count=None):
    body = "\n".join(" ".join(str(v) for v in f) for f in frames)
    return f"MOTION\nFrames: {len(frames) if count is None else count}\nFrame Time: {frame_time}\n{body}\n"


TWO_JOINTS = """HIERARCHY
ROOT Hips
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {
    OFFSET 0 5 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
"""


def rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    m = np.eye(4)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def trans(v):
    m = np.eye(4)
    m[:3, 3] = v
    return m


def world_at(model, t=0.0):
    return evaluate_numpy(model, model.name, t)[0]


def test_basic_structure(tmp_path):
    path = write(tmp_path, TWO_JOINTS + motion([[0, 0, 0, 0, 0, 0, 0, 0, 0], [1, 2, 3, 10, 20, 30, 40, 50, 60]]),
                 name="walk.bvh")
    m = oslecs.load(path)
    assert m.name == "walk" and list(m.clips) == ["walk"]
    assert m.skeleton.names == ("Hips", "Chest", "Chest_EndSite")
    assert list(m.skeleton.parents) == [-1, 0, 1]
    np.testing.assert_allclose(m.skeleton.rest_translation, [[1, 2, 3], [0, 5, 0], [0, 2, 0]])
    np.testing.assert_allclose(m.skeleton.rest_rotation, np.tile([0, 0, 0, 1], (3, 1)))
    np.testing.assert_allclose(m.skeleton.rest_scale, 1)
    assert m.units == "file units" and m.up_axis == "+Y" and m.source == str(path)
    assert dict(m.metadata) == {"frame_time": 0.1, "frames": 2, "format": "bvh", "position_channels": "add"}
    clip = m.clips["walk"]
    assert clip.frame_count == 2 and clip.duration == pytest.approx(0.1)
    assert list(clip.component_flags) == [0b111111, 0b111000, 0]
    times, values, _ = clip.track(0, TRANSLATION)
    np.testing.assert_allclose(times, [0, 0.1], rtol=1e-6)
    np.testing.assert_allclose(values, [[1, 2, 3], [2, 4, 6]])  # OFFSET + channels
    assert clip.track(1, TRANSLATION) is None and clip.track(2, ROTATION) is None
    w = world_at(m, 0.1)
    want = (trans([2, 4, 6]) @ rot("Z", 10) @ rot("Y", 20) @ rot("X", 30)
            @ trans([0, 5, 0]) @ rot("Z", 40) @ rot("X", 50) @ rot("Y", 60) @ trans([0, 2, 0]))
    np.testing.assert_allclose(w[2], want, atol=1e-5)
    assert m.mesh.num_vertices > 0


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_rotation_orders(tmp_path, order):
    names = " ".join(f"{a}rotation" for a in order)
    text = f"""HIERARCHY
ROOT A
{{
  OFFSET 0 0 0
  CHANNELS 3 {names}
  End Site
  {{
    OFFSET 1 2 3
  }}
}}
"""
    angles = [25.0, -70.0, 140.0]
    m = oslecs.load(write(tmp_path, text + motion([angles])))
    want = np.eye(4)
    for axis, a in zip(order, angles):
        want = want @ rot(axis, a)
    w = world_at(m)
    np.testing.assert_allclose(w[0], want, atol=1e-6)
    np.testing.assert_allclose(w[1, :3, 3], (want @ [1, 2, 3, 1])[:3], atol=1e-5)
    assert m.clips[m.name].component_flags[0] == 0b111000


def test_position_channels_on_non_root_and_partial(tmp_path):
    text = """HIERARCHY
ROOT R
{
  OFFSET 0 0 0
  CHANNELS 1 Yrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zposition Xrotation Xposition
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
"""
    m = oslecs.load(write(tmp_path, text + motion([[90, 5, 30, 7]])))
    clip = m.clips[m.name]
    assert list(clip.component_flags) == [0b010000, 0b001101, 0]
    np.testing.assert_allclose(clip.track(1, TRANSLATION)[1], [[8, 0, 5]])
    w = world_at(m)
    want = rot("Y", 90) @ trans([8, 0, 5]) @ rot("X", 30) @ trans([0, 1, 0])
    np.testing.assert_allclose(w[2], want, atol=1e-5)


def test_line_endings_tabs_and_frame_time_forms(tmp_path):
    base = TWO_JOINTS.replace("  ", "\t") + "MOTION\nFrames: 2\nFrame Time:\t.0083333\n1 2 3 4 5 6 7 8 9\n" \
        "\t9 8 7 6 5 4 3 2 1\t\n\n"
    ref = oslecs.load(write(tmp_path, base, name="lf.bvh"))
    crlf = oslecs.load(write(tmp_path, base, name="crlf.bvh", newline="\r\n"))
    mixed_text = base.replace("\n", "\r\n", 8)
    mixed = oslecs.load(write(tmp_path, mixed_text, name="mixed.bvh"))
    for m in (ref, crlf, mixed):
        assert m.metadata["frame_time"] == pytest.approx(0.0083333)
        assert m.metadata["frames"] == 2
        np.testing.assert_allclose(world_at(m, 0.0083333), world_at(ref, 0.0083333))
    assert ref.skeleton.names == ("Hips", "Chest", "Chest_EndSite")


def test_braces_on_shared_lines(tmp_path):
    text = ("HIERARCHY ROOT Hips { OFFSET 0 0 0 CHANNELS 3 Zrotation Yrotation Xrotation\n"
            "JOINT Leg{OFFSET 0 -1 0 CHANNELS 1 Xrotation End Site { OFFSET 0 -1 0 } } }\n")
    m = oslecs.load(write(tmp_path, text + motion([[0, 0, 0, 90]])))
    assert m.skeleton.names == ("Hips", "Leg", "Leg_EndSite")
    np.testing.assert_allclose(world_at(m)[2, :3, 3], [0, -1, -1], atol=1e-6)


def test_several_end_sites_and_roots(tmp_path):
    text = """HIERARCHY
ROOT Hand
{
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  End Site
  {
    OFFSET 1 0 0
  }
  End Site
  {
    OFFSET 0 1 0
  }
  End Site
  {
    OFFSET 0 0 1
  }
}
ROOT Prop
{
  OFFSET 5 0 0
  CHANNELS 0
}
"""
    m = oslecs.load(write(tmp_path, text + motion([[1, 1, 1]])))
    assert m.skeleton.names == ("Hand", "Hand_EndSite", "Hand_EndSite1", "Hand_EndSite2", "Prop")
    assert list(m.skeleton.parents) == [-1, 0, 0, 0, -1]
    np.testing.assert_allclose(world_at(m)[:, :3, 3], [[1, 1, 1], [2, 1, 1], [1, 2, 1], [1, 1, 2], [5, 0, 0]])


def test_frames_zero_and_one(tmp_path):
    zero = oslecs.load(write(tmp_path, TWO_JOINTS + "MOTION\nFrames: 0\nFrame Time: 0.1\n", name="zero.bvh"))
    clip = zero.clips["zero"]
    assert clip.frame_count == 0 and clip.duration == 0 and len(clip.times) == 0
    assert list(clip.component_flags) == [0b111111, 0b111000, 0]
    np.testing.assert_allclose(world_at(zero)[:, :3, 3], [[1, 2, 3], [1, 7, 3], [1, 9, 3]], atol=1e-6)
    one = oslecs.load(write(tmp_path, TWO_JOINTS + motion([[1, 1, 1, 0, 0, 90, 0, 0, 0]], "0"), name="one.bvh"))
    clip = one.clips["one"]
    assert clip.frame_count == 1 and clip.duration == 0
    np.testing.assert_allclose(world_at(one, 0.5)[1, :3, 3], [2, 3, 9], atol=1e-5)  # Rx(90): +Y -> +Z


def test_no_channels_at_all(tmp_path):
    text = "HIERARCHY\nROOT A\n{\n  OFFSET 1 2 3\n}\nMOTION\nFrames: 1000000000000\nFrame Time: 0.1\n"
    m = oslecs.load(write(tmp_path, text))
    assert m.metadata["frames"] == 1000000000000 and list(m.clips[m.name].component_flags) == [0]


def test_more_lines_than_frames_warns(tmp_path):
    path = write(tmp_path, TWO_JOINTS + motion([[0] * 9, [1] * 9, [2] * 9], count=2), name="extra.bvh")
    with pytest.warns(FormatWarning, match=r"extra\.bvh.*Frames: 2.*3 frame lines"):
        m = oslecs.load(path)
    assert m.metadata["frames"] == 2 and m.clips["extra"].frame_count == 2


# --------------------------------------------------------------------------- malformed input

def expect_error(path, line, match):
    with pytest.raises(FormatError, match=match) as info:
        oslecs.load(path)
    err = info.value
    assert path.name in str(err)
    assert err.line == line, str(err)
    if line is not None:
        assert f"line {line}:" in str(err)
    return err


FRAME9 = "0 0 0 0 0 0 0 0 0"


def test_truncated(tmp_path):
    # TWO_JOINTS is 15 lines; MOTION on 16, Frames 17, Frame Time 18, frames from 19.
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: 5\nFrame Time: 0.1\n{FRAME9}\n{FRAME9}\n")
    expect_error(path, 21, r"2 frame lines, expected 5")


def test_wrong_value_count(tmp_path):
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: 3\nFrame Time: 0.1\n{FRAME9}\n0 0 0 0\n{FRAME9}\n")
    expect_error(path, 20, r"expected 9 values.*got 4")


def test_non_numeric(tmp_path):
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: 3\nFrame Time: 0.1\n{FRAME9}\n{FRAME9}\n0 0 0 x1 0 0 0 0 0\n")
    expect_error(path, 21, r"expected a number.*'x1'")


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-Infinity"])
def test_non_finite(tmp_path, bad):
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: 2\nFrame Time: 0.1\n{FRAME9}\n0 0 {bad} 0 0 0 0 0 0\n")
    expect_error(path, 20, r"finite")


def test_huge_frame_count_fails_fast(tmp_path):
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: 1000000000000\nFrame Time: 0.1\n{FRAME9}\n")
    expect_error(path, 20, r"1 frame lines, expected 1000000000000")  # no allocation by the header


def test_empty_file_and_directory(tmp_path):
    expect_error(write(tmp_path, "", name="empty.bvh"), None, "empty")
    expect_error(write(tmp_path, " \n\t\r\n", name="blank.bvh"), None, "empty")
    d = tmp_path / "dir.bvh"
    d.mkdir()
    expect_error(d, None, "directory")


def test_missing_sections(tmp_path):
    expect_error(write(tmp_path, TWO_JOINTS, name="nomotion.bvh"), 16, "missing MOTION")
    expect_error(write(tmp_path, "\n" + TWO_JOINTS.replace("HIERARCHY\n", ""), name="nohier.bvh"), 2,
                 "expected 'HIERARCHY'.*'ROOT'")
    expect_error(write(tmp_path, TWO_JOINTS + "MOTION\nFrame Time: 0.1\n", name="noframes.bvh"), 17,
                 "expected 'Frames: N'.*'Frame Time: 0.1'")
    expect_error(write(tmp_path, TWO_JOINTS + "MOTION\nFrames: 1\n", name="notime.bvh"), 18,
                 "expected 'Frame Time: seconds', got end of file")


def test_unbalanced_braces(tmp_path):
    missing = TWO_JOINTS[: TWO_JOINTS.rindex("}")]  # drop the root's closing brace
    expect_error(write(tmp_path, missing + motion([[0] * 9]), name="open.bvh"), 15,
                 r"unbalanced braces: expected '}' to close joint 'Hips' \(opened on line 3\), got 'MOTION'")
    extra = TWO_JOINTS + "}\n"
    expect_error(write(tmp_path, extra + motion([[0] * 9]), name="close.bvh"), 16, r"unbalanced braces: '}'")
    expect_error(write(tmp_path, missing, name="eof.bvh"), 15, r"unbalanced braces.*end of file")


def test_unknown_channel_and_count_mismatch(tmp_path):
    text = TWO_JOINTS.replace("Zrotation Xrotation Yrotation", "Zrotation Wrotation Yrotation")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="unknown.bvh"), 9, r"unknown channel 'Wrotation'")
    text = TWO_JOINTS.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation")
    expect_error(write(tmp_path, text + motion([[0] * 10]), name="fewer.bvh"), 9,
                 r"count mismatch.*says 4 channels but only 3")
    text = TWO_JOINTS.replace("CHANNELS 3 Zrotation", "CHANNELS 2 Zrotation")
    expect_error(write(tmp_path, text + motion([[0] * 8]), name="more.bvh"), 9, r"count mismatch.*more names")
    text = TWO_JOINTS.replace("CHANNELS 3 Zrotation", "CHANNELS three Zrotation")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="count.bvh"), 9, r"channel count.*'three'")
    text = TWO_JOINTS.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Xrotation")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="twice.bvh"), 9, r"'Xrotation' appears twice")


def test_bad_offset_and_tokens(tmp_path):
    text = TWO_JOINTS.replace("OFFSET 0 5 0", "OFFSET 0 abc 0")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="walk.bvh"), 8,
                 r"^.*walk\.bvh, line 8: expected a number for OFFSET, got 'abc'$")
    text = TWO_JOINTS.replace("OFFSET 0 5 0", "OFFSET 0 nan 0")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="nan.bvh"), 8, r"finite number for OFFSET")
    text = TWO_JOINTS.replace("OFFSET 0 5 0", "OFFSET 0 5")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="short.bvh"), 9, r"OFFSET, got 'CHANNELS'")
    text = TWO_JOINTS.replace("JOINT Chest", "JIONT Chest")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="typo.bvh"), 6, r"got 'JIONT'")
    text = TWO_JOINTS.replace("JOINT Chest", "JOINT")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="noname.bvh"), 6, r"expected a joint name")
    text = TWO_JOINTS.replace("OFFSET 0 2 0", "CHANNELS 1 Xrotation")
    expect_error(write(tmp_path, text + motion([[0] * 9]), name="endch.bvh"), 12, r"End Site has no CHANNELS")


@pytest.mark.parametrize("frames, frame_time, line, match", [
    ("-1", "0.1", 17, "non-negative whole number of frames.*'-1'"),
    ("2.5", "0.1", 17, "whole number.*'2.5'"),
    ("many", "0.1", 17, "whole number.*'many'"),
    ("2", "0", 18, "seconds from 0.000001 to 3600.*'0'"),
    ("2", "-0.1", 18, "seconds from 0.000001 to 3600.*'-0.1'"),
    ("2", "fast", 18, "seconds from 0.000001 to 3600.*'fast'"),
    ("2", "nan", 18, "seconds from 0.000001 to 3600.*'nan'"),
    ("2", "1e-320", 18, "seconds from 0.000001 to 3600.*'1e-320'"),
    ("1", "-1", 18, "seconds from 0 to 3600.*'-1'"),
])
def test_bad_frame_header(tmp_path, frames, frame_time, line, match):
    path = write(tmp_path, TWO_JOINTS + f"MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n{FRAME9}\n{FRAME9}\n")
    expect_error(path, line, match)


def test_unknown_option(tmp_path):
    path = write(tmp_path, TWO_JOINTS + motion([[0] * 9]))
    with pytest.raises(oslecs.ApiError, match="scale"):
        oslecs.load(path, scale=2)

"""Every scene key, given a wrong value, is refused by validation with its key path and line.

The keys are walked from the schema itself (oslecs.scene_schema.SCENE), so a key added later is
covered without a new test: for each one a wrong type, a value out of its declared range, a
non-finite number, and (for a required key) its absence, each written into an otherwise valid
scene file and read back with read_scene, as `oslecs validate` does.
"""

import json
import math
import re

import pytest

from oslecs.scene import SceneError, read_scene
from oslecs.scene_schema import SCENE
from oslecs.schema import Key, Table

BASE = {"models": {"p": {"path": "procedural:humanoid"}},
        "crowd": [{"model": "p", "count": 2, "clip": "walk"}],
        "output": {"path": "out.mp4", "resolution": [64, 48], "duration": 0.2}}


def toml(value) -> str:
    """A parsed document written back as TOML (inline tables: every key on one line)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml(v)}" for k, v in value.items()) + "}"


def document(doc: dict) -> str:
    return "\n".join(f"{json.dumps(k)} = {toml(v)}" for k, v in doc.items()) + "\n"


def keys(table: Table, path: list):
    """(path segments, Key or Table, required) for every key of ``table``, depth first."""
    if table.entry is not None:
        yield from keys(table.entry, path + ["p"])
        return
    for name, spec in table.keys.items():
        here = path + [name] + ([0] if isinstance(spec, Table) and spec.array else [])
        yield here, spec, getattr(spec, "required", False)
        if isinstance(spec, Table):
            yield from keys(spec, here)


def out_of_range(key: Key):
    if "(> 0)" in key.type:
        return 0
    m = re.search(r"\((-?[\d.]+)\.\.(-?[\d.]+)\)|\(>= (-?[\d.]+)\)|\(<= (-?[\d.]+)\)", key.type)
    if not m:
        return None
    lo, hi, low, high = (None if g is None else float(g) for g in m.groups())
    value = (hi + 1) if hi is not None else (low - 1 if low is not None else high + 1)
    return int(value) if key.type.startswith("integer") else value


def wrong_values(spec):
    """Values ``spec`` must refuse: a table of an unknown key, a non-finite number, a type-specific one."""
    yield "table", {"no_such_key": 1}
    yield "nan", math.nan
    if isinstance(spec, Table):
        yield "string", "text"
        return
    t = spec.type
    if t.startswith(("number", "integer")):
        yield "string", "text"
        if t.startswith("integer"):
            yield "fraction", 1.5
    elif t == "boolean":
        yield "string", "yes"
    elif t.startswith("one of"):
        yield "choice", "no-such-choice"
    elif t.startswith("list"):
        yield "list", [True, "x"]
    elif t in ("string",):
        yield "number", 5
    bad = out_of_range(spec)
    if bad is not None:
        yield "range", bad


def set_at(doc, path, value):
    node = doc
    for seg, nxt in zip(path, path[1:]):
        child = node[seg] if (isinstance(node, list) or seg in node) else None
        if child is None or (isinstance(nxt, int) and not isinstance(child, list)):
            child = [] if isinstance(nxt, int) else {}
            node[seg] = child
        if isinstance(nxt, int) and not child:
            child.append({})
        node = child
    if value is KeyError:
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value


def dotted(path) -> str:
    out = ""
    for seg in path:
        out += f"[{seg}]" if isinstance(seg, int) else (f".{seg}" if out else seg)
    return out


CASES = []
for path, spec, required in keys(SCENE, []):
    leaf = path[:-1] if isinstance(path[-1], int) else path  # an array of tables: the array itself
    for label, value in wrong_values(spec):
        CASES.append(pytest.param(leaf, value, id=f"{dotted(leaf)}={label}"))
    if required:
        CASES.append(pytest.param(leaf, KeyError, id=f"{dotted(leaf)}=missing"))


def test_the_walk_covers_the_schema():
    walked = {dotted(p[0] if not isinstance(p[0][-1], int) else p[0][:-1]) for p in (c.values for c in CASES)}
    assert len(walked) > 100  # every key of every table; the count grows with the schema
    for key in ("crowd.placement.kind", "output.resolution", "models.p.retarget.map", "crowd.effects.kind",
                "level_of_detail.share_step", "camera.fov"):
        assert key in {re.sub(r"\[0\]", "", k) for k in walked}, key


@pytest.mark.parametrize("path, value", CASES)
def test_a_wrong_value_is_refused_with_its_key_path_and_line(tmp_path, path, value):
    import copy

    doc = copy.deepcopy(BASE)
    set_at(doc, path, value)
    scene = tmp_path / "scene.toml"
    scene.write_text(document(doc))
    with pytest.raises(SceneError) as e:
        read_scene(scene)
    want = dotted(path)
    found = [p for p in e.value.problems if p.path == want or p.path.startswith((want + ".", want + "["))]
    assert found, f"{want}: {[str(p) for p in e.value.problems]}"
    if value is not KeyError:  # (a missing key has no line of its own)
        assert all(p.line is not None for p in found), [str(p) for p in found]


def test_the_base_scene_is_valid(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(document(BASE))
    read_scene(scene)


# -- checks across keys, limits and resources ----------------------------------------------------

def scene_file(tmp_path, **changes):
    import copy

    doc = copy.deepcopy(BASE)
    for path, value in changes.items():
        set_at(doc, [int(s) if s.isdigit() else s for s in path.split("__")], value)
    scene = tmp_path / "scene.toml"
    scene.write_text(document(doc))
    return scene


@pytest.mark.parametrize("changes, key, message", [
    ({"crowd__0__placement": {"kind": "list", "positions": [[0, 0, 0]]}}, "crowd[0].placement.positions",
     "1 position listed for 2 characters"),
    ({"output__resolution": [65, 48]}, "output.resolution", "H.264 video (.mp4) needs an even width and height"),
    ({"output__resolution": [64, 20000]}, "output.resolution", "from 16 to 16384"),
    ({"output__duration": 0}, "output.duration", "expected at least one frame"),
    ({"output__duration": 1e6}, "output.duration", "more than 1,000,000 frames"),
    ({"output__duration": 1e9}, "output.duration", "more than 1,000,000 frames"),
    ({"output__duration": 1e308}, "output.duration", "magnitude at most 1e+15"),
    ({"output__frames": [5, 5]}, "output.frames", "0 <= first < end"),
    ({"output__path": "out.avi"}, "output.path", "unknown output type '.avi'"),
    ({"crowd__0__layers": [{"clip": "walk"}] * 70}, "crowd[0].layers", "at most 64"),
    ({"camera": {"mode": "follow", "group": 3}}, "camera.group", "the scene has 1 crowd group"),
    ({"camera": {"mode": "follow", "member": 2}}, "camera.member", "crowd group 0 has 2 characters, got 2"),
    ({"crowd__0__effects": [{"kind": "sway", "amplitude": [1, 2]}]}, "crowd[0].effects[0].amplitude",
     "amplitude expects a number or a distribution, got 2 numbers"),
    ({"crowd__0__effects": [{"kind": "look_at", "target": [1, 2]}]}, "crowd[0].effects[0].target",
     "target expects a list of 3 numbers, got 2 numbers"),
    ({"crowd__0__effects": [{"kind": "lean", "axis": {"uniform": [0, 1]}}]}, "crowd[0].effects[0].axis",
     "the option axis expects a list of 3 numbers"),
])
def test_checks_across_keys(tmp_path, changes, key, message):
    with pytest.raises(SceneError) as e:
        read_scene(scene_file(tmp_path, **changes))
    assert any(p.path == key and message in p.message and p.line for p in e.value.problems), e.value.report()


def run_cli(*args):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "oslecs", *map(str, args)], capture_output=True, text=True,
                          timeout=300)
    return done.returncode, done.stdout, done.stderr


def test_a_crowd_too_big_for_memory_is_refused_by_validate_and_run_before_any_work(tmp_path):
    scene = scene_file(tmp_path, crowd__0__count=10_000_000)
    rc, out, err = run_cli("validate", scene)
    assert rc == 2 and "10,000,000 characters of model 'p'" in err and "more than the memory available" in err, err
    assert "Traceback" not in err and "internal error" not in err
    rc, out, err = run_cli("run", scene, "--out", tmp_path / "x.mp4")
    assert rc == 2 and "needed" in err and list(tmp_path.iterdir()) == [scene], err
    rc, out, err = run_cli("validate", scene_file(tmp_path), "--max-memory", "1M")
    assert rc == 2 and "more than the limit set (1 MiB)" in err, err
    rc, out, err = run_cli("validate", scene_file(tmp_path), "--max-memory", "lots")
    assert rc == 2 and "expected a size such as 8G" in err, err


def test_the_estimate_counts_columns_renderer_and_gif_frames(tmp_path):
    from oslecs.limits import row_bytes
    from oslecs.runner import memory_estimate

    scene = read_scene(scene_file(tmp_path, crowd__0__count=1000))
    parts = dict(memory_estimate(scene))
    model = scene.models["p"]
    rows = next(b for what, b in parts.items() if what.startswith("1,000 characters"))
    levels = sum(level.mesh.num_vertices for level in model.levels)  # [level_of_detail] mesh_levels
    assert model.levels and rows == 1024 * row_bytes(2, model.skeleton.num_joints, model.mesh.num_vertices, levels)
    gif = dict(memory_estimate(scene, out="x.gif", frames=(0, 100)))
    assert "100 GIF frames held until encoded" in gif


def test_world_refuses_what_does_not_fit_and_unbounded_layers():
    import numpy as np

    from oslecs import ApiError, World
    from oslecs.errors import ResourceError
    from tests.synth import random_model

    model = random_model(1, joints=4, vertices=10)
    world = World(max_memory=2_000_000)
    ids = world.spawn(model, 100)
    with pytest.raises(ResourceError, match="characters of .* need"):
        world.spawn(model, 1_000_000)
    assert world.count(model) == 100  # nothing half-done
    with pytest.raises(ApiError, match="at most 64 layers"):
        world.set_layer(ids, 100_000, clip="c0")
    with pytest.raises(ApiError, match="not a model of this world"):
        world.vertices(random_model(2, joints=4, vertices=10))
    with pytest.raises(ApiError, match="max_memory"):
        World(max_memory=-1)
    with pytest.raises(ApiError, match="hold nan or inf"):
        world.spawn(model, 1, placement=np.full((4, 4), np.nan))


def test_unwritable_output_is_refused_before_any_work(tmp_path):
    scene = scene_file(tmp_path)
    rc, out, err = run_cli("run", scene, "--out", "/proc/x.mp4")
    assert rc == 2 and "cannot write in /proc" in err and "ffmpeg" not in err, err
    rc, out, err = run_cli("run", scene, "--out", tmp_path / "missing" / "x.mp4")
    assert rc == 2 and "does not exist" in err, err
    rc, out, err = run_cli("retarget", "humanoid", "humanoid", "--out", "/proc/x.bvh")
    assert rc == 2 and "cannot write in /proc" in err and "retargeted" not in out, (out, err)


def test_output_checks_before_work(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    from oslecs import ApiError
    from oslecs.errors import ResourceError
    from oslecs.runner import check_output, output_size_estimate

    (tmp_path / "frames").write_text("a file where the PNG folder would go")
    with pytest.raises(ApiError, match="is a file; an output without an extension is a folder"):
        check_output(tmp_path / "frames")
    (tmp_path / "x.mp4").mkdir()
    with pytest.raises(ApiError, match="is a folder; a .mp4 output is one file"):
        check_output(tmp_path / "x.mp4")
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    need = output_size_estimate("y", 640, 360, 300)
    with pytest.raises(ResourceError, match="needs about .* has 1000 bytes free"):
        check_output(tmp_path / "y", estimate=need)
    assert list(tmp_path.iterdir()) and not [p for p in tmp_path.iterdir() if ".partial-" in p.name]

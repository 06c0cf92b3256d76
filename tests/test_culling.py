"""Frustum culling (oslecs.culling): bounding spheres hold every skinned vertex, the frustum's planes
agree with the camera's own projection, and frames drawn and runs skinned with culling are the
frames without it, pixel for pixel."""

import numpy as np
import pytest

from oslecs import World
from oslecs.camera import Camera
from oslecs.culling import ViewDetail, frustum_planes, in_view, spheres
from oslecs.humanoid import humanoid


def _models():
    from tests.shared import ASSETS

    out = [pytest.param("humanoid", id="humanoid")]
    for rel in ("gltf/khronos/CesiumMan.glb", "gltf/khronos/Fox.glb", "gltf/mixamo/Soldier.glb",
                "gltf/quaternius/RobotExpressive.glb", "gltf/khronos/RiggedFigure.glb",
                "md5/bob/Bob.md5mesh"):
        missing = pytest.mark.skipif(not (ASSETS / rel).is_file(), reason=f"{rel} not in {ASSETS}")
        out.append(pytest.param(rel, id=rel.split("/")[-1], marks=missing))
    return out


def _load(name):
    if name == "humanoid":
        return humanoid()
    from oslecs.formats import load
    from tests.shared import ASSETS

    return load(ASSETS / name)


@pytest.mark.parametrize("name", _models())
def test_the_bounding_spheres_hold_every_skinned_vertex(name):
    """Every clip at eight times, characters placed, scaled and turned: no vertex outside its sphere."""
    model = _load(name)
    if model.mesh is None:
        pytest.skip("no mesh")
    world = World()
    rng = np.random.default_rng(0)
    for clip in list(model.clips)[:6] or [None]:
        n = 8
        place = np.zeros((n, 4, 4))
        for k in range(n):
            a = rng.uniform(0, 2 * np.pi)
            s = rng.uniform(0.5, 2.0)
            place[k, :3, :3] = s * np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
            place[k, :3, 3] = rng.uniform(-5, 5, 3)
            place[k, 3, 3] = 1.0
        dur = model.clips[clip].duration if clip else 0.0
        world.spawn(model, n, clip=clip, time=np.linspace(0, dur, n), placement=place)
    world.step(0.0)
    centre, radius = spheres(world, model)
    v = world.vertices(model).astype(np.float64)
    far = np.linalg.norm(v - centre[:, None], axis=2).max(axis=1)
    assert np.all(far <= radius), (far / radius).max()
    assert np.median(far / radius) > 0.3  # and not uselessly loose


def test_the_frustum_agrees_with_the_cameras_projection():
    cam = Camera(position=(1.0, 2.0, 8.0), target=(0.0, 0.5, 0.0), yfov_deg=50)
    planes = frustum_planes(cam, 16 / 9)
    rng = np.random.default_rng(1)
    p = rng.uniform(-20, 20, (4000, 3))
    xy, depth = cam.project(p, 1600, 900)
    inside_ref = (depth > cam.znear) & (depth < cam.zfar) & (xy[:, 0] >= 0) & (xy[:, 0] <= 1600) & \
        (xy[:, 1] >= 0) & (xy[:, 1] <= 900)
    d = p @ planes[:, :3].T + planes[:, 3]
    inside = np.all(d >= 0, axis=1)
    close = np.min(np.abs(d), axis=1) < 1e-6  # on a plane: either answer
    assert np.array_equal(inside[~close], inside_ref[~close])
    assert 0.05 < inside.mean() < 0.95


def _crowd(n=160, seed=0):
    world = World()
    model = humanoid()
    rng = np.random.default_rng(seed)
    place = np.tile(np.eye(4), (n, 1, 1))
    place[:, 0, 3], place[:, 2, 3] = rng.uniform(-25, 25, n), rng.uniform(-25, 25, n)
    ids = world.spawn(model, n, clip="walk", time=rng.uniform(0, 1, n), placement=place)
    return world, model, ids


def test_a_frame_drawn_with_culling_is_the_frame_without():
    from oslecs.render import Renderer

    world, model, _ = _crowd()
    world.step(0.0)
    cam = Camera(position=(2.0, 2.5, 10.0), target=(0.0, 1.0, 0.0))
    frames = {}
    for cull in (False, True):
        with Renderer(320, 180, culling=cull) as r:
            frames[cull] = r.render(world, cam)
            culled = r.last_timings["culled"]
    assert np.array_equal(frames[False], frames[True])
    assert culled > 60  # most of the crowd is out of view
    seen = in_view(world, model, cam, 320 / 180)
    assert culled == len(seen) - seen.sum()
    with Renderer(64, 36, culling=True, shadows="directional") as r:
        assert not r.culling  # a character out of view may cast a shadow into it


def test_skinning_culled_runs_give_the_same_frames(tmp_path):
    """A run with [level_of_detail] culling on and off: every frame equal, far fewer characters skinned."""
    from oslecs.cli import main

    scene = """[models.p]
path = "procedural:humanoid"
[[crowd]]
model = "p"
count = 120
clip = "walk"
time = {uniform = [0, 1]}
placement = {kind = "random", size = [40, 40]}
facing = "random"
travel = 1.2
[camera]
mode = "orbit"
target = [0, 1, 0]
radius = 9
height = 3
period = 6
[output]
duration = 0.5
fps = 30
resolution = [240, 136]
[level_of_detail]
culling = CULL
"""
    from PIL import Image

    frames = {}
    for cull in ("false", "true"):
        path = tmp_path / f"{cull}.toml"
        path.write_text(scene.replace("CULL", cull))
        out = tmp_path / cull
        assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
        frames[cull] = [np.asarray(Image.open(f)) for f in sorted(out.glob("*.png"))]
    assert len(frames["true"]) == 15
    for a, b in zip(frames["false"], frames["true"], strict=True):
        assert np.array_equal(a, b)


def test_skin_culling_skins_the_visible_and_catches_the_late():
    world, model, ids = _crowd(seed=2)
    world.step(0.0)
    cam = Camera(position=(0.0, 2.0, 9.0), target=(0.0, 1.0, 0.0))
    culling = ViewDetail()
    culling.before(world, cam, 16 / 9)
    assert culling.culled > 60
    before = world.vertices(model).copy()
    world.step(1 / 30)
    culling.after(world, cam, 16 / 9)
    skinned = np.any(world.vertices(model) != before, axis=(1, 2))
    seen = in_view(world, model, cam, 16 / 9)
    assert np.all(skinned[seen])  # every visible character has this frame's mesh
    assert skinned.sum() < len(ids) - 60  # the ones out of view were not skinned
    # a character moved into view between the decision and the frame is re-skinned at once
    culling.before(world, cam, 16 / 9)
    hidden = np.flatnonzero(~in_view(world, model, cam, 16 / 9))[0]
    row_pos = world.placements(model)[hidden, :3, 3]
    world.move(world.ids(model)[[hidden]], -row_pos[None].astype(np.float64))  # to the origin, in view
    world.step(1 / 30)
    culling.after(world, cam, 16 / 9)
    assert culling.missed >= 1
    assert world.table(model).columns["skin_enabled"][hidden] == 1


@pytest.mark.parametrize("rates", [False, True], ids=["every frame", "reduced update rates"])
def test_skin_culling_leaves_every_visible_mesh_as_without_it(rates):
    """Twin worlds, one skinned with culling: a moving camera, characters moved every frame (some
    jump into view), update rates 1, 2 and 3 or none; every character in view has, each frame, the
    very mesh of the world without culling."""
    worlds = [_crowd(n=90, seed=4) for _ in range(2)]
    for world, _, ids in worlds:
        if rates:
            world.set_update_rate(ids, np.arange(len(ids)) % 3 + 1)
        world.step(0.0)
    culling = ViewDetail()
    rng = np.random.default_rng(5)
    for f in range(24):
        cam = Camera(position=(6 * np.sin(f / 5), 2.0, 6 * np.cos(f / 5)), target=(0.0, 1.0, 0.0))
        moves = rng.normal(0, 0.03, (90, 3)) * [1, 0, 1]
        moves[::2] = 0.0  # half of them stand (held ones then keep their mesh without a re-skin)
        if f % 6 == 3:
            moves[f % 90] = -worlds[0][0].placements(worlds[0][1])[f % 90, :3, 3]  # a jump to the origin
        for world, model, ids in worlds:
            world.move(ids, moves)
        culling.before(worlds[1][0], cam, 16 / 9)
        for world, _, _ in worlds:
            world.step(1 / 30)
        culling.after(worlds[1][0], cam, 16 / 9)
        (wa, ma, _), (wb, mb, _) = worlds
        seen = in_view(wb, mb, cam, 16 / 9)
        assert np.array_equal(wa.vertices(ma)[seen], wb.vertices(mb)[seen]), f
        assert np.array_equal(wa.normals(ma)[seen], wb.normals(mb)[seen]), f
    assert culling.culled > 20

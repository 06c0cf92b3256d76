"""Impostors (oslecs.impostors): the atlas holds the character in every sprite, an impostor drawn
where its sprite was taken matches the mesh (silhouette, place, tint), far characters become
impostors with hysteresis, are not skinned while they are, and come back with a current mesh."""

import math

import numpy as np
import pytest

from oslecs import World
from oslecs.camera import Camera
from oslecs.culling import ViewDetail
from oslecs.humanoid import humanoid
from oslecs.impostors import AZIMUTHS, ELEVATIONS, IMPOSTOR, PHASES, frame_bounds

pytestmark = pytest.mark.filterwarnings("ignore:.*TBB.*")


@pytest.fixture(scope="module")
def model():
    return humanoid()


def test_the_atlas_holds_the_character_in_every_sprite(model):
    from oslecs.render import build_atlas

    atlas = build_atlas(model, "walk")
    tile = atlas.tile
    assert atlas.base.shape == (len(ELEVATIONS) * PHASES * tile, AZIMUTHS * tile, 4)
    tiles = atlas.base[..., 3].reshape(-1, tile, AZIMUTHS, tile).transpose(0, 2, 1, 3).reshape(-1, tile, tile)
    covered = (tiles > 127).mean(axis=(1, 2))
    assert np.all(covered > 0.02), covered.min()  # the character is in every sprite
    assert np.all(tiles[:, [0, -1]][:, :, [0, -1]] == 0)  # and inside it: the corners are empty
    assert np.all((atlas.crops >= 0) & (atlas.crops <= 1))
    assert np.all(atlas.crops[:, 2] > atlas.crops[:, 0]) and np.all(atlas.crops[:, 3] > atlas.crops[:, 1])
    # premultiplied: colour never over coverage; the untinted copy has the same coverage
    assert np.all(atlas.base[..., :3] <= atlas.base[..., 3:])
    assert np.array_equal(atlas.base[..., 3], atlas.fixed[..., 3])


def _pair(model, tint=None, size=96):
    """The character drawn as a mesh and as an impostor, seen from where a sprite was taken."""
    from oslecs.render import Renderer

    dur = model.clips["walk"].duration
    world = World()
    ids = world.spawn(model, 1, clip="walk", time=(3 + 0.5) / PHASES * dur, speed=0.0)
    world.step(0.0)
    c0, half = frame_bounds(model, "walk")
    el = math.radians(ELEVATIONS[1])
    distance = 60.0
    eye = c0 + distance * np.array([0.0, math.sin(el), math.cos(el)])
    fov = math.degrees(2 * math.atan(1.2 * half / distance))  # the sprite's square, nearly, fills the frame
    cam = Camera(position=tuple(eye), target=tuple(c0), yfov_deg=fov, znear=distance - 5, zfar=distance + 5)
    with Renderer(size, size, ground=False, shadows="none") as r:
        if tint is not None:
            r.set_tint(model, ids, tint)
        mesh = r.render(world, cam)
        world.set_mesh_level(ids, IMPOSTOR)
        world.step(0.0)
        far = r.render(world, cam)
        assert r.last_timings["impostors"] == 1
        empty = r.render(world, cam, characters=False)
    return mesh, far, empty


def test_an_impostor_seen_from_its_sprite_is_the_mesh(model):
    from benchmarks.quality import frame_quality, silhouette

    mesh, far, empty = _pair(model)
    q = frame_quality(mesh, far, empty)
    assert q["iou"] >= 0.85 and q["ssim"] >= 0.9, q
    a, b = silhouette(mesh, empty), silhouette(far, empty)
    for axis in (0, 1):
        ca, cb = np.nonzero(a)[axis].mean(), np.nonzero(b)[axis].mean()
        assert abs(ca - cb) < 1.0, (axis, ca, cb)  # in the same place
    # a tint colours the impostor as it colours the mesh
    mesh_t, far_t, _ = _pair(model, tint=(1.0, 0.3, 0.3))
    both = a & b
    for m, f in ((mesh_t, far_t), (mesh, far)):
        diff = np.abs(m[both].astype(float).mean(axis=0) - f[both].astype(float).mean(axis=0))
        assert np.all(diff < 12), diff
    assert mesh_t[both][:, 1].mean() < mesh[both][:, 1].mean() - 20  # (the tint did show)


def test_far_characters_become_impostors_are_not_skinned_and_come_back_current(model):
    world = World()
    n = 6
    place = np.tile(np.eye(4), (n, 1, 1))
    place[:, 2, 3] = -np.arange(n) * 12.0  # 0, 12, ... 60 m away
    world.spawn(model, n, clip="walk", time=np.linspace(0, 0.5, n), placement=place)
    world.step(0.0)
    cam = Camera(position=(0.0, 1.5, 6.0), target=(0.0, 1.0, -10.0))
    detail = ViewDetail(culling=False, height=180, impostor_below_px=20.0, impostor_share=1.0)
    detail.before(world, cam, 16 / 9)
    levels = world.mesh_levels(model).copy()
    assert levels[0] == 0 and levels[-1] == IMPOSTOR, levels
    lone = World()  # a character playing no clip (its rest pose) has no sprites: it stays a mesh
    lone.spawn(model, 1, placement=place[-1:])
    lone.step(0.0)
    detail_lone = ViewDetail(culling=False, height=180, impostor_below_px=20.0, impostor_share=1.0)
    detail_lone.before(lone, cam, 16 / 9)
    assert lone.mesh_levels(model)[0] != IMPOSTOR
    far = levels == IMPOSTOR
    before = world.vertices(model).copy()
    world.step(1 / 30)
    detail.after(world, cam, 16 / 9)
    after = world.vertices(model)
    assert np.array_equal(after[far], before[far])  # impostors are not skinned
    assert not np.any(np.all(after[~far] == before[~far], axis=(1, 2)))  # the others are
    # hysteresis: moving the camera a little closer does not bring them back ...
    k = int(np.flatnonzero(far)[0])
    depth = 6.0 + 12.0 * k
    nearer = Camera(position=(0.0, 1.5, 6.0 - 0.05 * depth), target=(0.0, 1.0, -10.0))
    detail.before(world, nearer, 16 / 9)
    assert world.mesh_levels(model)[k] == IMPOSTOR
    # ... much closer does, and their mesh is of this frame's pose
    close = Camera(position=(0.0, 1.5, 6.0 - 12.0 * k), target=(0.0, 1.0, -10.0 - 12.0 * k))
    detail.before(world, close, 16 / 9)
    assert world.mesh_levels(model)[k] == 0
    world.step(1 / 30)
    detail.after(world, close, 16 / 9)
    twin = World()
    twin.spawn(model, n, clip="walk", time=np.linspace(0, 0.5, n), placement=place)
    twin.step(0.0)
    twin.step(1 / 30)
    twin.step(1 / 30)
    np.testing.assert_allclose(world.vertices(model)[k], twin.vertices(model)[k], atol=1e-5)


def test_bad_impostor_thresholds_are_pinpointed(tmp_path):
    from oslecs.scene import SceneError, read_scene

    path = tmp_path / "s.toml"
    path.write_text('[models.p]\npath = "procedural:humanoid"\n[[crowd]]\nmodel = "p"\nclip = "walk"\n'
                    '[level_of_detail]\nimpostor_below_px = -3\n')
    with pytest.raises(SceneError, match=r"level_of_detail.impostor_below_px: expected a number .* \(line 7\)"):
        read_scene(path)
    path.write_text(path.read_text().replace("impostor_below_px = -3", "mesh_levels = 9"))
    with pytest.raises(SceneError, match=r"level_of_detail.mesh_levels: expected an integer between 0 and 6, "
                                         r"got 9 \(line 7\)"):
        read_scene(path)


def test_impostors_take_at_most_their_share_of_the_drawn_area_smallest_first(model):
    world = World()
    n = 50
    place = np.tile(np.eye(4), (n, 1, 1))
    place[:, 0, 3] = (np.arange(n) % 10 - 4.5) * 3.0
    place[:, 2, 3] = -40.0 - np.arange(n) * 0.5  # all small, each a little farther than the one before
    world.spawn(model, n, clip="walk", placement=place)
    world.step(0.0)
    cam = Camera(position=(0.0, 2.0, 0.0), target=(0.0, 1.0, -60.0))
    for share in (0.0, 0.1, 0.5, 1.0):
        detail = ViewDetail(culling=False, height=180, impostor_below_px=100.0, impostor_share=share)
        world.set_mesh_level(world.ids(model), 0)
        detail.before(world, cam, 16 / 9)
        far = world.mesh_levels(model) == IMPOSTOR
        if share == 1.0:
            assert far.all()
        else:
            assert far.sum() <= share * n * 1.3 + 1  # similar sizes: about the share by count
            if far.any():
                assert np.flatnonzero(far).min() > np.flatnonzero(~far).max() - 10  # the farthest ones
        assert (share == 0.0) == (not far.any())

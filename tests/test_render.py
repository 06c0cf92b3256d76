"""oslecs.render: silhouettes where the projected skinned vertices are, streaming, tints, textures, rebuilds."""

import io
import subprocess
import sys

import numpy as np
import pytest

from oslecs import ApiError, World
from oslecs.camera import AmbientLight, Camera, DirectionalLight, PointLight
from oslecs.model import ROTATION, Clip, Material, Model, Primitive, Skeleton, SkinnedMesh, Texture
from oslecs.procedural import bone_mesh
from tests.shared import asset

W, H = 160, 96
BACKGROUND = (0.2, 0.3, 0.4)


def figure(name="figure", colors=False, texture=None) -> Model:
    """A stick figure 1.8 units tall (feet at y = 0), its spine swaying about Y over one second."""
    names = ["hips", "spine", "head", "l_knee", "l_foot", "r_knee", "r_foot", "l_hand"]
    parents = [-1, 0, 1, 0, 3, 0, 5, 1]
    t = [[0, 0.9, 0], [0, 0.45, 0], [0, 0.45, 0], [0.15, -0.45, 0], [0, -0.45, 0], [-0.15, -0.45, 0],
         [0, -0.45, 0], [0.45, 0.1, 0]]
    sk = Skeleton(names, parents, t, np.tile([0, 0, 0, 1.0], (8, 1)), np.ones((8, 3)))
    bones = bone_mesh(sk, girth=0.25)
    angles = np.linspace(0, 2 * np.pi, 9)
    quats = np.stack([np.zeros(9), np.sin(angles * 0.3), np.zeros(9), np.cos(angles * 0.3)], axis=1)
    clip = Clip.from_tracks("sway", 8, {(1, ROTATION): (np.linspace(0, 1, 9), quats, "LINEAR")})
    v = bones.num_vertices
    uvs = None
    material = Material("body", base_color=(0.9, 0.8, 0.6, 1.0), texture=texture)
    if texture is not None:
        uvs = np.stack([(bones.positions[:, 0] + 1) / 2, bones.positions[:, 1] / 1.8], axis=1)
    mesh = SkinnedMesh(positions=bones.positions, normals=bones.normals, influence_joints=bones.influence_joints,
                       influence_weights=bones.influence_weights, palette_joints=bones.palette_joints,
                       palette_inverse_bind=bones.palette_inverse_bind,
                       primitives=(Primitive("body", 0, v, bones.primitives[0].triangles, material),),
                       uvs=uvs, colors=np.tile([1.0, 1.0, 1.0, 1.0], (v, 1)) if colors else None)
    return Model(name, sk, mesh, {"sway": clip})


def placements(xs):
    p = np.tile(np.eye(4), (len(xs), 1, 1))
    p[:, 0, 3] = xs
    return p


def crowd(model, xs=(-1.6, 0.0, 1.6), time=0.0):
    world = World()
    ids = world.spawn(model, len(xs), clip="sway", time=time, placement=placements(xs))
    return world, ids


CAMERA = Camera((0.0, 1.2, 6.0), (0.0, 0.9, 0.0), yfov_deg=40.0, znear=0.5, zfar=100.0)


def renderer(**kw):
    from oslecs.render import Renderer

    kw.setdefault("background", BACKGROUND)
    return Renderer(W, H, **kw)


def mask_of(frame, background=BACKGROUND):
    bg = np.round(np.asarray(background) * 255).astype(int)
    return np.any(np.abs(frame.astype(int) - bg) > 2, axis=2)


def bbox(mask):
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1])


def projected_bbox(world, model, row, camera=CAMERA):
    xy, depth = camera.project(world.vertices(model)[row], W, H)
    assert np.all(depth > 0)
    return np.array([xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max()])


# -- camera -----------------------------------------------------------------------------------
def test_camera_projects_target_to_the_centre_and_up_is_up():
    cam = Camera((0, 0, 5), (0, 0, 0), yfov_deg=90.0, znear=0.1, zfar=50)
    xy, depth = cam.project([[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 10]], 200, 100)
    np.testing.assert_allclose(xy[0], [100, 50])
    np.testing.assert_allclose(depth[:2], [5, 5])
    assert xy[1, 1] < 50 and xy[2, 0] > 100  # +Y goes up the image (smaller rows), +X right
    np.testing.assert_allclose(xy[1, 1], 50 - 50 * (1 / 5) / np.tan(np.pi / 4))
    assert depth[3] < 0  # behind the camera
    np.testing.assert_allclose(cam.view_matrix() @ [0, 0, 0, 1], [0, 0, -5, 1])


@pytest.mark.parametrize("kw, match", [
    (dict(position=(0, 0, 0), target=(0, 0, 0)), "coincide"),
    (dict(position=(0, 5, 0), target=(0, 0, 0)), "parallel"),
    (dict(yfov_deg=180), "yfov_deg"),
    (dict(znear=2.0, zfar=1.0), "znear"),
    (dict(position=(0, np.nan, 1)), "position"),
])
def test_camera_rejects_bad_parameters(kw, match):
    with pytest.raises(ApiError, match=match):
        Camera(**kw)


def test_renderer_rejects_bad_arguments():
    from oslecs.render import Renderer

    with pytest.raises(ApiError, match="width"):
        Renderer(0, 10)
    with pytest.raises(ApiError, match="msaa"):
        Renderer(10, 10, msaa=3)
    with pytest.raises(ApiError, match="shadows"):
        Renderer(10, 10, shadows="soft")
    with renderer() as r:
        world, _ = crowd(figure())
        with pytest.raises(ApiError, match="Camera"):
            r.render(world, "camera")
        with pytest.raises(ApiError, match="lights"):
            r.render(world, CAMERA, lights=["sun"])
        with pytest.raises(ApiError, match="rgb"):
            r.set_tint(world.models[0], [0, 1], np.ones((3, 3)))
    with pytest.raises(ApiError, match="closed"):
        r.render(world, CAMERA)


# -- geometry ---------------------------------------------------------------------------------
def test_silhouettes_land_where_the_projected_skinned_vertices_are():
    model = figure()
    world, _ = crowd(model, time=0.3)
    with renderer(ground=False, shadows="none") as r:
        for _ in range(3):
            frame = r.render(world, CAMERA)
            assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
            mask = mask_of(frame)
            covered = np.zeros_like(mask)
            for row in range(world.count(model)):
                want = projected_bbox(world, model, row)
                lo = np.floor(want[:2]).astype(int) - 4
                hi = np.ceil(want[2:]).astype(int) + 4
                window = np.zeros_like(mask)
                window[max(lo[1], 0):hi[1], max(lo[0], 0):hi[0]] = True
                got = bbox(mask & window)
                np.testing.assert_allclose(got, want, atol=2.0, err_msg=f"character {row}")
                covered |= window
            assert not np.any(mask & ~covered), "pixels drawn away from every character"
            world.step(0.2)


def test_ground_and_contact_shadows():
    model = figure()
    world, _ = crowd(model, xs=(0.0,))
    with renderer(shadows="none") as r:
        plain = r.render(world, CAMERA).astype(int)
    with renderer(shadows="contact") as r:
        shaded = r.render(world, CAMERA).astype(int)
    foot_x, foot_y = CAMERA.project([[0.0, 0.0, 0.25]], W, H)[0][0].astype(int)
    far_x, far_y = CAMERA.project([[2.5, 0.0, 1.0]], W, H)[0][0].astype(int)
    ground = plain[far_y, far_x]
    assert np.abs(ground - np.round(np.array(BACKGROUND) * 255)).max() > 10, "no ground drawn"
    assert shaded[foot_y, foot_x].sum() < plain[foot_y, foot_x].sum() - 30, "no darkening under the feet"
    np.testing.assert_array_equal(shaded[far_y, far_x], ground)


def test_streaming_changes_the_frame_and_matches_a_fresh_renderer():
    model = figure()
    world, _ = crowd(model)
    with renderer() as r:
        first = r.render(world, CAMERA)
        assert r.last_timings["rebuilt"] == 1
        world.step(0.25)
        second = r.render(world, CAMERA)
        assert r.last_timings["rebuilt"] == 0
        assert set(r.last_timings) >= {"upload_ms", "draw_ms", "readback_ms", "total_ms"}
    assert np.count_nonzero(np.any(first != second, axis=2)) > 20
    with renderer() as fresh:
        again = fresh.render(world, CAMERA)
    assert np.abs(again.astype(int) - second.astype(int)).max() <= 1


def test_same_state_renders_bit_identical_frames():
    model = figure()
    world, _ = crowd(model, time=0.4)
    with renderer(msaa=4) as r:
        a = r.render(world, CAMERA)
        b = r.render(world, CAMERA)
    np.testing.assert_array_equal(a, b)


def test_despawn_and_spawn_between_frames_rebuild_as_needed():
    model = figure()
    world, ids = crowd(model)
    with renderer() as r:
        r.render(world, CAMERA)
        world.despawn(ids[1:2])
        after_despawn = r.render(world, CAMERA)
        assert r.last_timings["rebuilt"] == 0  # fewer characters: same buffers, shorter draw
        more = world.spawn(model, 12, clip="sway", placement=placements(np.linspace(-3, 3, 12) + 0.05))
        after_spawn = r.render(world, CAMERA)
        assert r.last_timings["rebuilt"] == 1  # past capacity
        world.despawn(more)
        world.despawn(ids[[0, 2]])
        empty = r.render(world, CAMERA)
    with renderer() as fresh:
        world2, _ = crowd(model, xs=(-1.6, 1.6))
        np.testing.assert_array_equal(fresh.render(world2, CAMERA), after_despawn)
    assert np.count_nonzero(np.any(after_spawn != after_despawn, axis=2)) > 50
    with renderer() as fresh:
        np.testing.assert_array_equal(fresh.render(World(), CAMERA), empty)


# -- colour -----------------------------------------------------------------------------------
def test_tint_changes_that_character_only_and_follows_its_entity():
    model = figure(colors=True)
    world, ids = crowd(model)
    with renderer(ground=False, shadows="none") as r:
        plain = r.render(world, CAMERA).astype(int)
        r.set_tint(model, ids[2], (1.0, 0.2, 0.2))
        tinted = r.render(world, CAMERA).astype(int)
        windows = []
        for row in range(3):
            x0, _, x1, _ = projected_bbox(world, model, row)
            windows.append(slice(int(x0) - 3, int(x1) + 4))
        for row in (0, 1):
            np.testing.assert_array_equal(tinted[:, windows[row]], plain[:, windows[row]])
        third = mask_of(plain)[:, windows[2]]
        before, after = plain[:, windows[2]][third], tinted[:, windows[2]][third]
        assert after[:, 1].mean() < before[:, 1].mean() - 20  # green and blue drop, red stays
        assert abs(after[:, 0].mean() - before[:, 0].mean()) < 3
        world.despawn(ids[0])  # the last row moves into row 0: its tint must move with it
        moved = r.render(world, CAMERA).astype(int)
        np.testing.assert_array_equal(moved[:, windows[2]], tinted[:, windows[2]])
        np.testing.assert_array_equal(moved[:, windows[1]], plain[:, windows[1]])
        r.clear_tint(model)
        np.testing.assert_array_equal(r.render(world, CAMERA)[:, windows[2]], plain[:, windows[2]])


def test_lights_change_shading():
    model = figure()
    world, _ = crowd(model, xs=(0.0,))
    with renderer(ground=False, shadows="none") as r:
        default = r.render(world, CAMERA).astype(int)
        dim = r.render(world, CAMERA, lights=[AmbientLight(intensity=0.1)]).astype(int)
        lit = r.render(world, CAMERA, lights=[AmbientLight(intensity=0.1), PointLight((0, 2, 3), intensity=40),
                                              DirectionalLight((0, 0, -1), intensity=2)]).astype(int)
    m = mask_of(default)
    assert dim[m].mean() < default[m].mean() - 20
    assert lit[m].mean() > dim[m].mean() + 20


def _checker_png() -> bytes:
    from PIL import Image

    img = np.zeros((16, 16, 3), np.uint8)
    img[:8, :8] = img[8:, 8:] = (255, 0, 0)
    img[:8, 8:] = img[8:, :8] = (0, 255, 0)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def test_a_texture_renders_with_its_colours():
    tex = Texture("checker", "image/png", data=_checker_png())
    model = figure(texture=tex)
    world, _ = crowd(model, xs=(0.0,))
    with renderer(ground=False, shadows="none") as r:
        frame = r.render(world, CAMERA).astype(int)
    px = frame[mask_of(frame)]
    reddish = np.count_nonzero(px[:, 0] > px[:, 1] + 40)
    greenish = np.count_nonzero(px[:, 1] > px[:, 0] + 40)
    assert reddish > 20 and greenish > 20


def test_cesium_man_texture_gives_non_uniform_colour():
    import oslecs

    model = oslecs.load(asset("gltf/khronos/CesiumMan.glb"))
    world = World()
    world.spawn(model, 1, clip=next(iter(model.clips)))
    cam = Camera.framing(world.vertices(model)[0], aspect=W / H)
    with renderer(ground=False, shadows="none") as r:
        frame = r.render(world, cam).astype(int)
    px = frame[mask_of(frame)]
    assert len(px) > 500
    assert px.std(axis=0).max() > 25  # white suit, blue and green patterns


def test_import_oslecs_does_not_import_gl():
    code = ("import sys, oslecs, oslecs.camera, oslecs.video; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('pyrender', 'OpenGL', 'pyglet')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr

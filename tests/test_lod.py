"""Mesh levels of detail (oslecs.lod): every level of every shared model keeps the original
vertices with their weights, UVs and materials; its recorded error bounds the true distance (a
brute-force numpy measure); the disk cache is used and survives damage; characters are skinned at
their level (against a numpy reference); levels are chosen with hysteresis; frames drawn with
levels stay within issue 23's quality budget and are bit for bit today's with levels off."""

import glob
import warnings

import numpy as np
import pytest

from oslecs import World
from oslecs.camera import Camera
from oslecs.errors import ApiError, FormatWarning
from oslecs.humanoid import humanoid
from oslecs.lod import HYSTERESIS, build_levels, choose_levels, with_mesh_levels
from tests.shared import ASSETS


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OSLECS_CACHE_DIR", str(tmp_path / "cache"))


def _rigged():
    files = sorted(glob.glob(str(ASSETS / "gltf" / "**" / "*.gl*"), recursive=True))
    files += sorted(glob.glob(str(ASSETS / "md5" / "**" / "*.md5mesh"), recursive=True))
    if not files:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no shared models under {ASSETS}"))]
    return [pytest.param(f, id=f.split("/")[-1]) for f in files]


def _distance_to_triangles(points, a, b, c):
    """(P,) distance of each point to the nearest of the triangles (T,) a, b, c: the plane's foot
    when it falls inside, else the nearest point of the three edges (numpy, brute force)."""
    p = points[:, None, :]
    n = np.cross(b - a, c - a)
    area = np.linalg.norm(n, axis=1)
    unit = n / np.where(area > 0, area, 1)[:, None]
    h = np.einsum("ptk,tk->pt", p - a[None], unit)
    foot = p - h[..., None] * unit[None]
    inside = np.ones(h.shape, bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ptk,tk->pt", np.cross(v - u, foot - u[None]), unit) >= -1e-12
    best = np.where(inside & (area > 0)[None], np.abs(h), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.einsum("ptk,tk->pt", p - u[None], e) / np.maximum(np.sum(e * e, axis=1), 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (u[None] + t[..., None] * e[None]), axis=2))
    return best.min(axis=1)


@pytest.mark.parametrize("path", _rigged())
def test_every_level_keeps_original_vertices_and_bounds_its_error(path):
    from oslecs.formats import load

    model = load(path)
    mesh = model.mesh
    levels = build_levels(model, 4)
    if mesh.num_triangles > 200:
        assert levels, "a mesh of hundreds of triangles gets levels"
    last = mesh.num_triangles
    for level in levels:
        lm, src = level.mesh, level.source
        assert lm.num_triangles < last
        last = lm.num_triangles
        assert len(lm.primitives) == len(mesh.primitives)
        for p, q in zip(mesh.primitives, lm.primitives):
            assert q.material is p.material  # material boundaries: each primitive simplified on its own
            own = src[q.vertex_start:q.vertex_start + q.vertex_count]
            assert np.all((own >= p.vertex_start) & (own < p.vertex_start + p.vertex_count))
            t = q.triangles
            assert np.all((t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2]))
        np.testing.assert_array_equal(lm.positions, mesh.positions[src])
        np.testing.assert_array_equal(lm.influence_joints, mesh.influence_joints[src])
        np.testing.assert_allclose(lm.influence_weights, mesh.influence_weights[src], atol=1e-6)  # renormalised
        if mesh.uvs is not None:
            np.testing.assert_array_equal(lm.uvs, mesh.uvs[src])
        # the recorded error bounds every original vertex's true distance to the level's surface
        for p, q in zip(mesh.primitives, lm.primitives):
            if not len(q.triangles):
                continue
            pts = np.asarray(mesh.positions[p.vertex_start:p.vertex_start + p.vertex_count], np.float64)
            tri = np.asarray(lm.positions, np.float64)[q.triangles + q.vertex_start]
            pts = pts[:: max(1, len(pts) // 400)]
            d = _distance_to_triangles(pts, tri[:, 0], tri[:, 1], tri[:, 2])
            assert d.max() <= level.error * (1 + 1e-4) + 1e-6, (p.name, d.max(), level.error)


def test_levels_are_cached_on_disk_and_a_damaged_cache_is_made_again(tmp_path, monkeypatch):
    import fast_simplification

    model = humanoid()
    first = build_levels(model, 3)
    assert first
    files = list((tmp_path / "cache" / "lod").glob("*.npz"))
    assert len(files) == 1

    def refuse(*args, **kwargs):
        raise AssertionError("simplified again")

    with monkeypatch.context() as m:
        m.setattr(fast_simplification, "simplify", refuse)
        again = build_levels(model, 3)  # from the cache
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.source, b.source)
        assert a.error == b.error
        for p, q in zip(a.mesh.primitives, b.mesh.primitives):
            np.testing.assert_array_equal(p.triangles, q.triangles)
    files[0].write_bytes(b"not a zip")
    with pytest.warns(FormatWarning, match="unreadable mesh-level cache"):
        remade = build_levels(model, 3)
    assert [lv.mesh.num_triangles for lv in remade] == [lv.mesh.num_triangles for lv in first]
    # another count of levels is another entry; a read-only cache folder is no error
    (tmp_path / "cache" / "lod").chmod(0o500)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert build_levels(model, 2)
    finally:
        (tmp_path / "cache" / "lod").chmod(0o700)


def test_bad_level_counts_are_refused():
    for bad in (-1, 7, 2.5, True, "3"):
        with pytest.raises(ApiError, match="mesh_levels"):
            build_levels(humanoid(), bad)
    assert build_levels(humanoid(), 0) == ()


def _numpy_skin(mesh, world_matrices):
    """Linear blend skinning, the obvious way: (V, 3) positions of one character."""
    skin = world_matrices[mesh.palette_joints].astype(np.float64) @ mesh.palette_inverse_bind.astype(np.float64)
    v = np.concatenate([mesh.positions, np.ones((mesh.num_vertices, 1))], axis=1)
    out = np.zeros((mesh.num_vertices, 3))
    for k in range(mesh.max_influences):
        m = skin[mesh.influence_joints[:, k]]
        out += mesh.influence_weights[:, k, None] * np.einsum("vij,vj->vi", m, v)[:, :3]
    return out


def test_characters_are_skinned_at_their_level():
    model = with_mesh_levels(humanoid(), 3)
    top = len(model.levels)
    assert top >= 2
    world = World()
    ids = world.spawn(model, 23, clip="walk", time=np.linspace(0, 1, 23))
    world.step(0.0)
    full = world.vertices(model).copy()
    chosen = np.arange(23) % (top + 1)
    world.set_mesh_level(ids, chosen)
    world.step(0.0)  # the same pose, skinned at each character's level
    np.testing.assert_array_equal(world.mesh_levels(model), chosen)
    for k in range(1, top + 1):
        rows = np.flatnonzero(chosen == k)
        lv = world.level_vertices(model, k)
        src = model.levels[k - 1].source
        np.testing.assert_allclose(lv[rows], full[rows][:, src], atol=1e-5)
        m = world.joint_world_matrices(model)[rows[0]]
        np.testing.assert_allclose(lv[rows[0]], _numpy_skin(model.levels[k - 1].mesh, m), atol=1e-4)
        n = world.level_normals(model, k)[rows]
        np.testing.assert_allclose(np.linalg.norm(n, axis=2), 1.0, atol=1e-5)
    # a level past the last is the last; the full mesh's rows at level 0 moved on, the others held
    world.set_mesh_level(ids[:1], 99)
    assert world.mesh_levels(model)[0] == top
    with pytest.raises(ApiError, match="mesh levels 0 to"):
        world.level_vertices(model, top + 1)
    with pytest.raises(ApiError, match="whole numbers"):
        world.set_mesh_level(ids[:1], -2)
    with pytest.raises(ApiError, match="whole numbers"):
        world.set_mesh_level(ids[:1], 1.5)


def test_levels_are_chosen_by_projected_error_with_hysteresis():
    errors = np.array([0.0, 0.01, 0.04, 0.1])
    # 1 px tolerance: pixels per unit 50 -> level 1 (2 px at level 2 is over), 15 -> level 2
    ppu = np.array([50.0, 15.0, 5.0, 2000.0])
    assert choose_levels(errors, ppu, np.zeros(4), 1.0).tolist() == [1, 2, 3, 0]
    # near the switching distance of level 1 -> 2 (ppu 25): a character at 1 stays at 1 until
    # level 2's error is HYSTERESIS under the tolerance, one at 2 stays at 2 until its error is over
    edge = 1.0 / 0.04
    for ppu_now, cur, want in ((edge * 0.99, 1, 1), (edge / HYSTERESIS * 0.99, 1, 2), (edge * 0.99, 2, 2),
                               (edge * 1.01, 2, 1)):
        assert choose_levels(errors, [ppu_now], [cur], 1.0).tolist() == [want], (ppu_now, cur)


def _grid(model, n, seed=0, depth=1.5):
    side = int(np.ceil(np.sqrt(n)))
    place = np.tile(np.eye(4), (n, 1, 1))
    place[:, 0, 3] = (np.arange(n) % side - (side - 1) / 2) * 1.5
    place[:, 2, 3] = -(np.arange(n) // side) * depth
    world = World()
    clip = "walk" if "walk" in model.clips else next(iter(model.clips))
    dur = model.clips[clip].duration
    ids = world.spawn(model, n, clip=clip, time=np.random.default_rng(seed).uniform(0, dur, n), placement=place)
    return world, ids


@pytest.mark.parametrize("name", ["humanoid", "gltf/khronos/CesiumMan.glb"])
def test_frames_with_levels_stay_within_the_quality_budget(name):
    """A crowd receding from the camera to 60 m, drawn as a run draws it by default (levels within
    PIXEL_ERROR, impostors below IMPOSTOR_BELOW_PX, culling) against full detail."""
    from benchmarks.quality import IOU_BUDGET, SSIM_BUDGET, frame_quality
    from oslecs.culling import ViewDetail
    from oslecs.impostors import IMPOSTOR_BELOW_PX
    from oslecs.lod import PIXEL_ERROR
    from oslecs.render import Renderer

    if name == "humanoid":
        model = humanoid()
    else:
        from tests.shared import asset

        from oslecs.formats import load

        model = load(asset(name))
    lod = with_mesh_levels(model, 4)
    w, h = 320, 180
    cam = Camera(position=(0.0, 2.5, 6.0), target=(0.0, 0.5, -20.0))
    frames = {}
    for tag, m in (("full", model), ("lod", lod)):
        world, ids = _grid(m, 120, depth=5.5)
        detail = ViewDetail(culling=True, pixel_error=PIXEL_ERROR if tag == "lod" else None, height=h,
                            impostor_below_px=IMPOSTOR_BELOW_PX if tag == "lod" else None)
        with Renderer(w, h, ground_size=80.0) as r:
            world.step(0.0)
            for _ in range(3):
                detail.before(world, cam, w / h)
                world.step(1 / 30)
                detail.after(world, cam, w / h)
            frames[tag] = r.render(world, cam)
            frames["empty"] = r.render(world, cam, characters=False)
        if tag == "lod":
            counts = detail.level_counts[m.name]  # levels 0, 1, ..., then impostors
            assert counts[0] < 60 and sum(counts[1:]) > 60, counts  # most are drawn coarser
    q = frame_quality(frames["full"], frames["lod"], frames["empty"])
    assert q["ssim"] >= SSIM_BUDGET and q["iou"] >= IOU_BUDGET, q
    assert q["mae"] > 0  # the levels were drawn


def test_a_model_with_levels_at_level_0_draws_todays_frame():
    from oslecs.render import Renderer

    model = humanoid()
    lod = with_mesh_levels(model, 3)
    cam = Camera(position=(0.0, 2.0, 7.0), target=(0.0, 1.0, 0.0))
    out = []
    for m in (model, lod):
        world, _ = _grid(m, 12)
        world.step(0.1)
        with Renderer(160, 90, ground_size=30.0) as r:
            out.append(r.render(world, cam))
    assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize("name", ["demo.toml", "crossing.toml"])
def test_scene_frames_with_level_of_detail_stay_within_the_budget(name):
    """A scene file's frames drawn with its level-of-detail defaults against full detail."""
    from benchmarks.quality import IOU_BUDGET, SSIM_BUDGET, scene_quality
    from tests.shared import ROOT

    q = scene_quality(ROOT / "scenes" / name, frames=(0, 4), resolution=(320, 180))
    assert q["frames"] == 4
    assert q["ssim"] >= SSIM_BUDGET and q["iou"] >= IOU_BUDGET, q

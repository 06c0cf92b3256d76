"""Planted feet (systems.feet, World.plant_feet) and the ground's height field (oslecs.ground):
foot sliding over whole walks with starts, stops and turns, feet on uneven ground, the legs'
lengths, the stage's bounds against the animated pose, and the errors."""

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from benchmarks.agents import foot_sliding
from benchmarks.feet import hills as _hills
from oslecs import World, locomotion
from oslecs.agents import Point
from oslecs.errors import ApiError
from oslecs.ground import HeightField
from oslecs.humanoid import humanoid
from oslecs.profile import model_profile
from oslecs.runner import build
from oslecs.scene import SceneError, read_scene
from systems import feet as stage

SCENES = Path(__file__).resolve().parent.parent / "scenes"


# -- the height field ---------------------------------------------------------------------------

def test_heights_are_bilinear_and_extend_flat_beyond_the_grid():
    rng = np.random.default_rng(0)
    h = rng.normal(size=(7, 9))
    field = HeightField(h, origin=(-2.0, 1.0), spacing=0.5)
    ref = RegularGridInterpolator((1.0 + 0.5 * np.arange(7), -2.0 + 0.5 * np.arange(9)), h)  # (z, x)
    x, z = rng.uniform(-2.0, 2.0, 500), rng.uniform(1.0, 4.0, 500)
    assert np.allclose(field.height(x, z), ref(np.stack([z, x], 1)), atol=1e-12)
    # outside: the nearest edge's height
    assert field.height(-10.0, 1.0) == pytest.approx(h[0, 0])
    assert field.height(100.0, 100.0) == pytest.approx(h[-1, -1])
    assert field.height(0.0, -50.0) == pytest.approx(ref([[1.0, 0.0]])[0])


def test_normals_match_finite_differences_of_the_heights():
    field = _hills()
    rng = np.random.default_rng(1)
    x, z = rng.uniform(-4.5, 14.5, 200), rng.uniform(-4.5, 14.5, 200)
    e = 1e-6
    dx = (field.height(x + e, z) - field.height(x - e, z)) / (2 * e)
    dz = (field.height(x, z + e) - field.height(x, z - e)) / (2 * e)
    ref = np.stack([-dx, np.ones_like(dx), -dz], 1)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.allclose(field.normal(x, z), ref, atol=1e-5)
    assert np.allclose(field.normal(-30.0, -30.0), [0.0, 1.0, 0.0])


def test_the_height_fields_mesh_lies_on_its_heights():
    field = _hills()
    mesh = field.mesh(subdivide=2)
    v = mesh.vertices
    assert np.allclose(v[:, 1], field.height(v[:, 0], v[:, 2]))
    assert np.all(mesh.face_normals[:, 1] > 0)  # facing up


@pytest.mark.parametrize("heights, kwargs, message", [
    ([[0, 1]], {}, "at least 2 x 2"),
    ([[0, 1], [0, np.nan]], {}, "row 1, column 1"),
    ([[0, 1e30], [0, 0]], {}, "row 0, column 1 .* magnitude"),
    ([[0, 1], [0, 1]], {"spacing": 0}, "spacing"),
    ([[0, 1], [0, 1]], {"origin": (1, 2, 3)}, "origin"),
    ("hills", {}, "2-D grid"),
])
def test_a_bad_height_field_is_refused(heights, kwargs, message):
    with pytest.raises(ApiError, match=message):
        HeightField(heights, **kwargs)


# -- feet over whole walks --------------------------------------------------------------------

@pytest.mark.parametrize("speed", [0.5, 0.8, 1.3, 2.0])
def test_planted_feet_do_not_slide_over_a_whole_walk_with_start_and_stop(speed):
    """Start from standing, walk 12 s, stop at the point: <= 3 cm/m planted-foot travel (the issue's
    bound); without planting the same walk slides more (the metric sees it)."""
    planted = foot_sliding(humanoid(), speeds=(speed,), seconds=12.0, plant=True, threshold=0.03)[f"{speed:g}"]
    free = foot_sliding(humanoid(), speeds=(speed,), seconds=12.0, threshold=0.03)[f"{speed:g}"]
    assert planted["walked_m"] > speed * 8
    assert planted["sliding_cm_per_m"] <= 3.0, planted
    assert free["sliding_cm_per_m"] > 3.0 and planted["sliding_cm_per_m"] < 0.5 * free["sliding_cm_per_m"]


def test_planted_feet_do_not_slide_in_a_turning_walk():
    r = foot_sliding(humanoid(), speeds=(0.8, 1.3), seconds=10.0, plant=True, turn=True, threshold=0.03)
    assert all(v["sliding_cm_per_m"] <= 3.0 for v in r.values()), r


def test_cesium_mans_planted_feet_do_not_slide():
    from oslecs.formats import load
    from tests.shared import asset

    model = locomotion.in_place(load(asset("gltf/khronos/CesiumMan.glb")))
    gait = locomotion.gait(model, idle=None, cycles=["animation_0"])
    r = foot_sliding(model, speeds=(0.5, 0.8, 1.2), seconds=10.0, gait=gait, plant=True, threshold=0.03)
    assert all(v["sliding_cm_per_m"] <= 3.0 for v in r.values()), r


def _walk(model, gait, *, plant, ground=None, seconds=8.0, speed=1.0, turn=False, rate=1, stand=False):
    """Feet ``(F, 4, 3)`` (ankles and toes, left then right), the feet group's targets, and the
    legs' bone lengths ``(F, 2, 2)`` of one agent walking toward a point."""
    prof = model_profile(model)
    joints = [prof.roles[f"{s}_{r}"] for s in ("left", "right") for r in ("foot", "toe")]
    legs = [[prof.roles[f"{s}_{r}"] for r in ("upper_leg", "lower_leg", "foot")] for s in ("left", "right")]
    world = World(layers=3)
    world.set_ground(ground)
    ids = world.spawn(model, 1)
    world.add_agents(ids, speed=speed, gait=gait)
    if plant:
        world.plant_feet(ids)
    if rate > 1:
        world.set_update_rate(ids, rate)
    if not stand:
        world.set_goals(ids, Point((speed * seconds * 0.4, speed * seconds) if turn else (0.0, speed * seconds)))
    feet, targets, bones, hips = [], [], [], []
    for f in range(int(seconds * 30)):
        world.step(1 / 30 if f else 0.0)
        m = world.joint_world_matrices(model)[0].astype(np.float64)
        feet.append(m[joints, :3, 3])
        bones.append([[np.linalg.norm(m[a, :3, 3] - m[b, :3, 3]) for a, b in ((u, k), (k, e))] for u, k, e in legs])
        hips.append(m[prof.roles["hips"], :3, 3])
        g = world.table(model).feet
        targets.append(None if g is None else g.target[0, :, :3].copy())
    return np.array(feet), targets, np.array(bones), np.array(hips)


@pytest.fixture(scope="module")
def walker():
    model = locomotion.in_place(humanoid())
    return model, locomotion.gait(model)


def test_planting_keeps_the_legs_lengths_and_reaches_its_targets(walker):
    model, gait = walker
    for ground in (None, _hills()):
        feet, targets, bones, _ = _walk(model, gait, plant=True, ground=ground, turn=True)
        rest = _walk(model, gait, plant=False, seconds=0.1)[2][0]
        assert np.allclose(bones, rest[None], atol=2e-4)  # two-bone IK keeps the thigh and shin
        reach = np.linalg.norm(feet[:, [0, 2]] - np.array(targets), axis=2)
        # metres, a leg of 0.87 m: a target near full extension is approached softly (the solver's
        # 2%), one beyond it makes the foot step
        assert np.percentile(reach, 99) < 0.015 and reach.max() < 0.03


def test_planted_feet_stay_near_the_animated_ones_and_move_no_faster(walker):
    """A lock holds a foot back at most its drift bound; releases and steps do not snap."""
    model, gait = walker
    free = _walk(model, gait, plant=False, turn=True)[0]
    planted = _walk(model, gait, plant=True, turn=True)[0]
    leg = float(np.sum(_walk(model, gait, plant=False, seconds=0.1)[2][0, 0]))  # thigh + shin
    off = np.linalg.norm(planted - free, axis=2)
    assert off.max() <= (stage.MAX_DRIFT + 0.05) * leg
    jump_free = np.linalg.norm(np.diff(free, axis=0), axis=2).max()
    jump = np.linalg.norm(np.diff(planted, axis=0), axis=2).max()
    assert jump <= 1.7 * jump_free, (jump, jump_free)


def test_feet_follow_uneven_ground(walker):
    """Over hills the planted soles sit on the ground under them (as on flat ground: the toe joint
    2.5 cm over the sole), where unplanted feet sink in and float; no sole goes under."""
    model, gait = walker
    hills = _hills()
    for speed in (0.8, 1.4):
        flat = _walk(model, gait, plant=True, speed=speed)[0]
        on = _walk(model, gait, plant=True, ground=hills, speed=speed)[0]
        off = _walk(model, gait, plant=False, ground=hills, speed=speed)[0]

        def sole(f, ground):
            h = f[..., 1] - (0.0 if ground is None else ground.height(f[..., 0], f[..., 2]))
            return np.minimum(h[:, [0, 2]], h[:, [1, 3]])  # (F, 2): each foot's lower joint over the ground

        lowest_flat = np.percentile(sole(flat, None), 2)
        s_on, s_off = sole(on, hills), sole(off, hills)
        assert s_on.min() > lowest_flat - 0.01
        assert abs(np.percentile(s_on, 2) - lowest_flat) < 0.01
        assert s_off.min() < lowest_flat - 0.03  # the animated feet go into the hill
        # the benchmark's metric (planted within 1.2% of a leg of the lowest): <= 3 cm/m; a band of 3%
        # also counts the first frames of each swing, which the hills lower by the drop of the hips
        slide = foot_sliding(humanoid(), speeds=(speed,), seconds=8.0, plant=True, ground=hills)
        assert slide[f"{speed:g}"]["sliding_cm_per_m"] <= 3.0, slide
        wide = foot_sliding(humanoid(), speeds=(speed,), seconds=8.0, plant=True, ground=hills, threshold=0.03)
        assert wide[f"{speed:g}"]["sliding_cm_per_m"] <= 6.0, wide


def test_hips_drop_for_the_downhill_foot(walker):
    """Standing across a slope that falls 1 in 2 towards +x: the hips go down by the lower foot's drop."""
    model, gait = walker
    ramp = HeightField(np.tile(np.linspace(5.0, -5.0, 21)[None], (21, 1)), origin=(-10.0, -10.0), spacing=1.0)
    _, targets, _, hips = _walk(model, gait, plant=True, ground=ramp, seconds=2.0, stand=True)
    _, _, _, hips_free = _walk(model, gait, plant=False, ground=ramp, seconds=2.0, stand=True)
    drop = float(np.min(ramp.height(targets[-1][:, 0], targets[-1][:, 2]) - ramp.height(0.0, 0.0)))
    assert drop < -0.03
    assert hips[-1, 1] - hips_free[-1, 1] == pytest.approx(drop, abs=0.003)


def test_feet_untouched_on_flat_ground_without_locks_but_for_dips_into_it(walker):
    """Without locks on flat ground the stage changes nothing, except to lift a foot that the
    animation dips into the floor (here the blend from idle into the walk dips a toe 2.5 cm)."""
    model, gait = walker
    a = _walk(model, gait, plant=False, seconds=3.0, speed=1.0)[0]
    world = World(layers=3)
    ids = world.spawn(model, 1)
    world.add_agents(ids, speed=1.0, gait=gait)
    world.plant_feet(ids, lock=False)
    world.set_goals(ids, Point((0.0, 3.0)))
    prof = model_profile(model)
    joints = [prof.roles[f"{s}_{r}"] for s in ("left", "right") for r in ("foot", "toe")]
    g = world.table(model).feet
    floor = np.stack([g.sole[:, 0], g.sole[:, 1]], 1).reshape(-1) - stage.FLOOR_TOLERANCE * g.length[0]
    dips = 0
    for f in range(90):
        world.step(1 / 30 if f else 0.0)
        b = world.joint_world_matrices(model)[0][joints, :3, 3]
        if np.all(a[f, :, 1] >= floor):
            assert np.array_equal(b, a[f].astype(np.float32)), f
        else:
            dips += 1
            assert np.all(b[:, 1] >= floor - 1e-4), f
    assert 0 < dips < 10


def test_planted_feet_at_a_reduced_update_rate(walker):
    model, gait = walker
    feet = _walk(model, gait, plant=True, rate=3, seconds=4.0)[0]
    assert np.all(np.isfinite(feet))
    r = foot_sliding(humanoid(), speeds=(1.0,), seconds=6.0, plant=True, threshold=0.03)
    assert r["1"]["sliding_cm_per_m"] <= 3.0


def test_despawned_characters_leave_the_feet_group(walker):
    model, gait = walker
    world = World(layers=3)
    place = np.tile(np.eye(4), (4, 1, 1))
    place[:, 0, 3] = [0.0, 2.0, 4.0, 6.0]
    ids = world.spawn(model, 4, placement=place)
    world.add_agents(ids, gait=gait)
    world.plant_feet(ids)
    world.set_goals(ids, Point((0.0, 5.0)))
    for _ in range(5):
        world.step(1 / 30)
    world.despawn(ids[1:3])
    g = world.table(model).feet
    assert g.entities.tolist() == [ids[0], ids[3]]
    assert np.array_equal(g.rows, world.rows(g.entities))
    for _ in range(5):
        world.step(1 / 30)
    world.stop_planting_feet(ids[[0, 3]])
    assert world.table(model).feet is None


def test_plant_feet_errors(walker):
    from tests.synth import random_model

    model, _ = walker
    world = World()
    ids = world.spawn(model, 2)
    with pytest.raises(ApiError, match="tilt"):
        world.plant_feet(ids, tilt=2.0)
    with pytest.raises(ApiError, match="legs\\[0\\]"):
        world.plant_feet(ids, legs=[["LeftUpLeg", "LeftLeg"]])
    with pytest.raises(ApiError, match="legs\\[0\\].*Nope"):
        world.plant_feet(ids, legs=[["LeftUpLeg", "LeftLeg", "Nope"]])
    blob = random_model(0)
    other = world.spawn(blob, 1)
    with pytest.raises(ApiError, match="no left_upper_leg"):
        world.plant_feet(other)
    with pytest.raises(ApiError, match="HeightField"):
        world.set_ground([[0, 1], [1, 0]])


# -- scenes ---------------------------------------------------------------------------------------

def test_the_hillside_scene_stands_its_agents_on_the_hills():
    scene = read_scene(SCENES / "hillside.toml")
    assert scene.ground is not None and not scene.ground.is_flat()
    run = build(scene)
    world = run.world
    model = run.groups[0].model
    assert world.table(model).feet is not None and len(world.table(model).feet) == 20
    for _ in range(60):
        world.step(1 / 30)
    state = world.agent_state()
    ids = state["entity"]
    place = world.placements(model)[world.rows(ids)]
    assert np.allclose(place[:, 1, 3], scene.ground.height(state["position"][:, 0], state["position"][:, 1]),
                       atol=1e-4)


def _scene(tmp_path, ground: str, feet: str = "") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f"""
[models.p]
path = "procedural:humanoid"
[[crowd]]
model = "p"
count = 2
placement = {{kind = "line", start = [0, 0, 0], end = [2, 0, 0]}}
clip = "walk"
travel = 1.1
{feet}
[ground]
{ground}
""")
    return p


def test_a_height_field_from_a_file_and_characters_travelling_over_it(tmp_path):
    np.save(tmp_path / "h.npy", np.array([[0.0, 0.5, 1.0], [0.2, 0.4, 0.0], [0.0, 0.1, 0.3]]))
    scene = read_scene(_scene(tmp_path, 'heights_file = "h.npy"\nspacing = 4.0'))
    assert scene.ground.heights.shape == (3, 3) and scene.ground.origin == (-4.0, -4.0)
    run = build(scene)
    model = run.groups[0].model
    assert run.world.table(model).feet is not None  # "auto" over a height field
    for _ in range(30):
        run.travel(1 / 30)
        run.world.step(1 / 30)
    p = run.world.placements(model)[run.world.rows(run.groups[0].ids)]
    assert np.allclose(p[:, 1, 3], scene.ground.height(p[:, 0, 3], p[:, 2, 3]), atol=1e-4)


@pytest.mark.parametrize("ground, feet, key, message", [
    ("heights = [[0, 1], [0]]", "", "ground.heights[1]", "expected 2 heights"),
    ("heights = [[0, 1], [0, true]]", "", "ground.heights[1][1]", "height in metres"),
    ('heights = [[0, 1], [0, 1]]\nheights_file = "h.npy"', "", "ground.heights_file", "not both"),
    ('heights_file = "missing.npy"', "", "ground.heights_file", "no such file"),
    ("heights = [[0, 1], [0, 1]]\nspacing = -1", "", "ground.spacing", ""),
    ("", '[crowd.feet]\nplant = "sometimes"', "crowd[0].feet.plant", "auto"),
    ("", '[crowd.feet]\nlegs = [["LeftUpLeg", "Knee", "LeftFoot"]]', "crowd[0].feet.legs[0]", "Knee"),
])
def test_scene_ground_and_feet_errors_name_the_key(tmp_path, ground, feet, key, message):
    with pytest.raises(SceneError) as e:
        read_scene(_scene(tmp_path, ground, feet))
    text = e.value.report()
    assert key in text and message in text, text


# -- every rig the shared assets hold -------------------------------------------------------------

def _shared(pattern):
    from tests.shared import ASSETS

    return sorted(ASSETS.glob(pattern)) or [pytest.param(None, marks=pytest.mark.skip(
        reason=f"no shared assets ({pattern}) under {ASSETS} (set OSLECS_SHARED)"))]


def _legs_or_skip(model):
    from oslecs.feet import leg_chains

    try:
        return leg_chains(model)
    except ApiError as e:
        pytest.skip(f"{model.name}: no humanoid legs to plant ({e})")


def _played(model, plant, seconds=4.0):
    """Every clip of ``model`` on its own character, its root motion kept, for ``seconds``: the
    feet ``(F, n, 3)`` of each character and the legs' bone lengths ``(F, n, L, 2)``."""
    prof = model_profile(model)
    sides = [[prof.roles[f"{s}_{r}"] for r in ("foot", "toe") if f"{s}_{r}" in prof.roles] for s in ("left", "right")]
    joints = sum(sides, [])
    legs = _legs_or_skip(model)
    world = World()
    clips = list(model.clips) or [None]
    place = np.tile(np.eye(4), (len(clips), 1, 1))
    place[:, 0, 3] = 3.0 * np.arange(len(clips)) * float(np.ptp(model.skeleton.rest_world[:, :3, 3], axis=0).max())
    ids = np.concatenate([world.spawn(model, 1, clip=c, placement=place[k]) for k, c in enumerate(clips)])
    if plant:
        world.plant_feet(ids)
    feet, bones = [], []
    for f in range(int(seconds * 30)):
        world.step(1 / 30 if f else 0.0)
        m = world.joint_world_matrices(model)[world.rows(ids)].astype(np.float64)
        feet.append(m[:, joints][:, :, :3, 3])
        bones.append([[[np.linalg.norm(m[i, b, :3, 3] - m[i, a, :3, 3]) for a, b in ((u, k), (k, e))]
                       for u, k, e, _ in legs] for i in range(len(ids))])
    return np.array(feet), np.array(bones), [len(s) for s in sides], legs


@pytest.mark.parametrize("path", _shared("gltf/**/*.gl*") + _shared("bvh/**/*.bvh") + _shared("md5/**/*.md5mesh"),
                         ids=lambda p: getattr(p, "name", "none"))
def test_planted_feet_on_every_rig_playing_its_clips(path):
    """Each rig with humanoid legs, every clip played with its root motion: planting keeps the
    legs' lengths and the pose finite, slides no foot more than the clip does, and where the
    rig has an idle, walk and run the whole walk planted stays within 3 cm/m."""
    import warnings

    from benchmarks.agents import planted_travel
    from oslecs.errors import FormatWarning
    from oslecs.formats import load

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)  # (a BVH's frame count one off: its own test's)
        model = load(path)
    free, animated, sides, legs = _played(model, plant=False)
    planted, bones, _, _ = _played(model, plant=True)
    assert np.all(np.isfinite(planted))
    leg = float(np.median(np.sum(animated, axis=3)))  # thigh + shin
    assert np.allclose(bones, animated, atol=1e-4 * leg)  # (clips may animate bone lengths: as animated)
    for c in range(free.shape[1]):  # per clip: the planted feet slide no more than the animated ones
        a = planted_travel(free[:, c], sides, 0.012 * leg)
        b = planted_travel(planted[:, c], sides, 0.012 * leg)
        assert b <= a + 0.01 * leg, (list(model.clips)[c] if model.clips else None, a, b)
    try:
        gait = locomotion.gait(locomotion.in_place(model))
    except ApiError:
        return  # no walk to drive
    scale = 1.0 if 0.3 < leg < 3.0 else 0.85 / leg  # a rig in centimetres or inches: to a person's size
    r = foot_sliding(model, speeds=(0.6, 1.2), seconds=8.0, gait=gait, plant=True, scale=scale)
    assert all(v["sliding_cm_per_m"] <= 3.0 for v in r.values()), r

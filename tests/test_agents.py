"""Agents: avoidance against RVO2, determinism, overlap, goals reached, obstacles never crossed, foot
sliding, the scene keys and their errors. Every measure here is computed from the agents' positions or
the characters' joints with plain numpy / scipy, not with the kernels under test."""

import math
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.spatial import cKDTree

from benchmarks.agents import crossing, foot_sliding
from oslecs import World
from oslecs.agents import Circle, Exits, Path as PathGoal, Point, Polygon, Rectangle, Wall, Wander, Waypoints
from oslecs.errors import ApiError
from oslecs.humanoid import humanoid
from oslecs.runner import build
from oslecs.scene import SceneError, read_scene
from systems.avoidance import Avoidance, avoid
from systems.schedule import AGENT_FRAME, check

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def _dots(n, placement=None):
    from tests.synth import random_model

    model = random_model(0, joints=3, vertices=8)
    world = World(layers=1)
    ids = world.spawn(model, n, placement=placement)
    return world, model, ids


def _placements(xz):
    p = np.tile(np.eye(4), (len(xz), 1, 1))
    p[:, 0, 3], p[:, 2, 3] = xz[:, 0], xz[:, 1]
    return p


def test_agent_stages_declared():
    assert check(AGENT_FRAME) == []


def test_orca_matches_rvo2():
    """One step of ORCA from the same state as RVO2 (pyrvo): every agent's new velocity agrees where
    no two agents overlap (RVO2 computes in float32); with most agents overlapping, 98% do."""
    pyrvo = pytest.importorskip("pyrvo", reason="pyrvo (RVO2) is not installed: pip install pyrvo")
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(15), np.arange(15)), -1).reshape(-1, 2) * 0.8
    for pos, share in ((grid + rng.uniform(-0.05, 0.05, grid.shape), 1.0), (rng.uniform(0, 12, (300, 2)), 0.98)):
        n = len(pos)
        vel, pref = rng.normal(0, 0.6, (n, 2)), rng.normal(0, 1.0, (n, 2))
        new = np.zeros((n, 2))
        avoid(pos, vel, np.full(n, 0.3), pref, np.full(n, 2.0), new, np.zeros((0, 5)), dt=1 / 30,
              neighbour_distance=3.0, max_neighbours=10, horizon=2.0, obstacle_horizon=1.0, scratch=Avoidance())
        sim = pyrvo.RVOSimulator(1 / 30, 3.0, 10, 2.0, 1.0, 0.3, 2.0)
        for i in range(n):
            sim.add_agent((float(pos[i, 0]), float(pos[i, 1])))
            sim.set_agent_velocity(i, (float(vel[i, 0]), float(vel[i, 1])))
            sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
        sim.do_step()
        ref = np.array([[sim.get_agent_velocity(i).x, sim.get_agent_velocity(i).y] for i in range(n)])
        close = np.linalg.norm(ref - new, axis=1) < 1e-3
        assert np.mean(close) >= share, np.flatnonzero(~close)
        assert np.mean(np.linalg.norm(new - pref, axis=1) > 1e-3) > 0.3  # avoidance did change velocities


def _crossing_world(n=400, seed=0):
    start, goal = crossing(n, seed)
    world, _, ids = _dots(n, _placements(start))
    world.add_agents(ids, radius=0.25, speed=1.3, max_speed=2.0)
    world.set_goals(ids, Point(goal))
    return world, ids


def test_same_result_for_any_thread_count():
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        try:
            world, _ = _crossing_world(300)
            for _ in range(40):
                world.step(1 / 30)
            runs.append(world.agent_state()["position"].tobytes())
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert runs[0] == runs[1]


def test_no_overlap_at_two_agents_per_square_metre():
    """Centre distance >= 95% of the radii sum in 99.9% of agent-frames (the issue's measure)."""
    world, ids = _crossing_world(400)
    start, goal = crossing(400, 0)
    left0 = np.linalg.norm(goal - start, axis=1)
    close = total = 0
    for _ in range(240):
        world.step(1 / 30)
        p = world.agent_state()["position"]
        d, _ = cKDTree(p).query(p, k=2)
        close += int(np.sum(d[:, 1] < 0.95 * 0.5))
        total += len(p)
    assert close / total <= 0.001, close / total
    st = world.agent_state()  # and they get on through the jam
    assert np.mean(np.linalg.norm(goal - st["position"], axis=1)) < 0.8 * np.mean(left0)


def test_crossing_scene_agents_reach_their_goals_in_time():
    """Every agent of scenes/crossing.toml arrives within 1.5x its straight-line time."""
    scene = read_scene(SCENES / "crossing.toml")
    run = build(scene)
    w = run.world
    st = w.agent_state()
    start, speed = st["position"], st["speed"]
    arrived_at = np.full(len(start), np.inf)
    w.step(0.0)
    for f in range(1, 30 * 30):
        w.step(1 / 30)
        a = w.agent_state()["arrived"]
        arrived_at[a & np.isinf(arrived_at)] = f / 30
        if a.all():
            break
    goal = w.agent_state()["target"]
    straight = (np.linalg.norm(goal - start, axis=1) - 1.0) / speed  # reach 0.5 (default) ... minus a little
    assert np.all(np.isfinite(arrived_at)), np.flatnonzero(np.isinf(arrived_at))
    assert np.max(arrived_at / straight) <= 1.5, np.max(arrived_at / straight)


def _crosses(p0, p1, a, b):
    """Segments p0-p1 (n, 2) properly crossing segment a-b."""
    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))
    return (orient(p0, p1, a) * orient(p0, p1, b) < 0) & (orient(a, b, p0) * orient(a, b, p1) < 0)


@pytest.mark.parametrize("name", ["evacuation", "procession"])
def test_no_agent_passes_through_an_obstacle(name):
    from oslecs.scene_agents import scene_obstacles

    scene = read_scene(SCENES / f"{name}.toml")
    run = build(scene)
    w = run.world
    shapes = scene_obstacles(scene.data)
    edges, discs, polys = [], [], []
    for o in shapes:
        if isinstance(o, Circle):
            discs.append((np.asarray(o.center), o.radius))
        else:
            pieces = o.pieces()
            edges.extend(pieces[:, :4])
            if isinstance(o, (Polygon, Rectangle)):
                polys.append((o.polygon() if isinstance(o, Rectangle) else o).corners())
    edges = np.asarray(edges)
    w.step(0.0)
    prev = w.agent_state()["position"]
    moved = 0.0
    for _ in range(20 * 30):
        w.step(1 / 30)
        p = w.agent_state()["position"]
        moved += float(np.sum(np.linalg.norm(p - prev, axis=1)))
        for a, b in zip(edges[:, :2], edges[:, 2:]):
            assert not np.any(_crosses(prev, p, a[None], b[None]))
        for c, r in discs:
            assert np.all(np.linalg.norm(p - c, axis=1) >= r)
        for poly in polys:
            from matplotlib.path import Path as MplPath

            assert not np.any(MplPath(poly).contains_points(p))
        prev = p
    assert moved > 100.0  # they did walk


@pytest.mark.parametrize("speed", [0.8, 1.3, 2.0])
def test_feet_grip_the_ground_in_a_steady_walk(speed):
    """Planted-foot travel per metre walked, while walking steadily: well within 3 cm/m."""
    r = foot_sliding(humanoid(), speeds=(speed,), seconds=5.0, window=(1.5, 4.0))[f"{speed:g}"]
    assert r["walked_m"] > speed * 3
    assert r["sliding_cm_per_m"] <= 1.0, r


def test_feet_over_a_whole_walk_with_start_and_stop():
    """Start, walk 12 s and stop at 1.3 m/s, feet not planted: the whole walk (3.3 cm/m; the idle/walk
    transitions slide without planted feet, tests/test_feet.py). A bound that catches regressions of
    the speed matching."""
    r = foot_sliding(humanoid(), speeds=(1.3,), seconds=12.0)["1.3"]
    assert r["sliding_cm_per_m"] <= 4.0, r


def test_cesium_man_walks_without_sliding():
    from oslecs import locomotion
    from oslecs.formats import load
    from tests.shared import asset

    model = locomotion.in_place(load(asset("gltf/khronos/CesiumMan.glb")))
    gait = locomotion.gait(model, idle=None, cycles=["animation_0"])  # its one clip, a walk
    r = foot_sliding(model, speeds=(0.8,), seconds=5.0, window=(1.5, 4.0), gait=gait)["0.8"]
    assert r["sliding_cm_per_m"] <= 3.0, r


def test_gait_measures_the_procedural_walk():
    from oslecs import locomotion

    m = humanoid()
    g = locomotion.gait(m)
    assert g.idle == "idle" and g.cycles == ("walk", "run")
    assert g.cycle_speeds[0] == pytest.approx(m.metadata["walk_speed"], rel=0.01)
    assert g.cycle_speeds[1] == pytest.approx(m.metadata["run_speed"], rel=0.01)


def test_root_motion_is_taken_out():
    """A clip whose root travels becomes one whose root stays; its measured speed is kept."""
    from oslecs import locomotion
    from oslecs.table import sample_world
    from tests.synth import travelling_humanoid

    m = travelling_humanoid(speed=1.2)
    before = locomotion.clip_motion(m, "walk")
    inplace = locomotion.in_place(m)
    after = locomotion.clip_motion(inplace, "walk")
    assert before.root_speed == pytest.approx(1.2, rel=0.02)
    assert after.root_speed < 0.05
    w = sample_world(inplace, "walk", [0.0, inplace.clips["walk"].duration / 2])
    assert abs(w[1, 0, 2, 3] - w[0, 0, 2, 3]) < 0.05


def test_goals_of_every_kind():
    world, _, ids = _dots(5, _placements(np.array([[0.0, 0], [3, 0], [6, 0], [9, 0], [12, 0]])))
    world.add_agents(ids, radius=0.3, speed=1.5)
    world.set_obstacles([Wall(((-5, 20), (20, 20)))])
    world.set_goals(ids[0], Point((0, 6)))
    world.set_goals(ids[1], Waypoints(((3, 4), (5, 4)), reach=0.5))
    world.set_goals(ids[2], PathGoal(((6, 0), (6, 5), (9, 8)), width=0.0))
    world.set_goals(ids[3], Wander((7, 2, 11, 6)), seed=4)
    world.set_goals(ids[4], Exits(((12, 5), (30, 0)), then=((12, 9), (40, 0))))
    for _ in range(30 * 20):
        world.step(1 / 30)
    st = world.agent_state()
    p = st["position"]
    assert st["arrived"][[0, 1, 2, 4]].all() and not st["arrived"][3]
    assert np.linalg.norm(p[0] - (0, 6)) < 0.6 and np.linalg.norm(p[1] - (5, 4)) < 0.6
    assert np.linalg.norm(p[2] - (9, 8)) < 0.9 and np.linalg.norm(p[4] - (12, 9)) < 0.7
    assert 6.5 <= p[3, 0] <= 11.5 and 1.5 <= p[3, 1] <= 6.5


def test_characters_follow_their_agents():
    m = humanoid()
    from oslecs import locomotion

    world = World()
    ids = world.spawn(m, 2, placement=_placements(np.array([[0.0, 0], [3, 0]])))
    world.add_agents(ids, speed=1.0, gait=locomotion.gait(m))
    world.set_goals(ids, Point(np.array([[0.0, 10], [3, -10]])))
    for _ in range(60):
        world.step(1 / 30)
    st = world.agent_state()
    place = world.placements(m)
    assert np.allclose(place[:, [0, 2], 3], st["position"], atol=1e-5)
    forward = place[:, :3, 2]  # the humanoid faces +z in its model space
    assert forward[0, 2] > 0.99 and forward[1, 2] < -0.99  # turned to walk the other way
    layer = world.layer_state(ids, 1)  # the walk cycle, played near rate speed / walk speed
    assert np.allclose(layer["speed"], 1.0 / m.metadata["walk_speed"], rtol=0.02)


def test_despawned_agents_leave():
    world, _, ids = _dots(4, _placements(np.array([[0.0, 0], [2, 0], [4, 0], [6, 0]])))
    world.add_agents(ids)
    world.set_goals(ids, Point((0, 5)))
    world.despawn(ids[1:3])
    world.step(1 / 30)
    assert world.agent_state()["entity"].tolist() == [ids[0], ids[3]]


def test_api_errors():
    world, _, ids = _dots(3, _placements(np.array([[0.0, 0], [2, 0], [4, 0]])))
    world.set_obstacles([Circle((4, 0), 0.5)])
    with pytest.raises(ApiError, match="inside or within their radius of an obstacle"):
        world.add_agents(ids)
    world.add_agents(ids[:2])
    with pytest.raises(ApiError, match="agent already"):
        world.add_agents(ids[:1])
    with pytest.raises(ApiError, match="radius"):
        world.add_agents(ids[2:], radius=float("nan"))
    with pytest.raises(ApiError, match="at least 2 points"):
        world.set_goals(ids[:2], PathGoal(((0, 0),)))
    with pytest.raises(ApiError, match="inside obstacle"):
        world.set_goals(ids[:2], Point((4, 0.1)))
    with pytest.raises(ApiError, match="not an agent"):
        world.set_goals(ids[2:], Point((1, 1)))
    with pytest.raises(ApiError, match="finite"):
        world.set_goals(ids[:2], Point((math.inf, 0)))
    with pytest.raises(ApiError, match="one point, or one per agent"):
        world.set_goals(ids[:2], Point(np.zeros((3, 2))))
    with pytest.raises(ApiError, match="unknown setting"):
        world.set_avoidance(neighbor_dist=3)


def _scene(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text('[models.p]\npath = "procedural:humanoid"\n' + text)
    return p


@pytest.mark.parametrize("text, where, what", [
    ('[[crowd]]\nmodel = "p"\ncount = 2\n[crowd.agents]\ngoal = {kind = "path", points = [[0, 0]]}\n',
     "crowd[0].agents.goal.points", "at least two points"),
    ('[[crowd]]\nmodel = "p"\ncount = 2\n[crowd.agents]\ngoal = {kind = "point"}\n',
     "crowd[0].agents.goal.at", "required"),
    ('[[crowd]]\nmodel = "p"\ncount = 4\nplacement = {kind = "grid", spacing = 0.4}\n[crowd.agents]\n',
     "crowd[0].placement", "overlap where they start"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\ngoal = {kind = "point", at = [5, 0]}\n'
     '[[obstacles]]\nkind = "circle"\ncenter = [5, 0]\nradius = 1\n', "crowd[0].agents.goal.at", "inside obstacles[0]"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\ngoal = {kind = "point", at = [50, 0]}\n'
     '[avoidance]\narea = [-10, -10, 10, 10]\n', "crowd[0].agents.goal.at", "outside the walkable area"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\n[[obstacles]]\nkind = "rectangle"\ncenter = [0, 0]\n'
     'size = [2, 2]\n', "crowd[0].placement", "inside (or within its radius of) obstacles[0]"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\nspeed = -1\n', "crowd[0].agents.speed", ""),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\nspeed = nan\n', "crowd[0].agents.speed", "finite"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\ngoal = {kind = "exits", exits = [[1, 0]], '
     'then = [[2, 0], [3, 0]]}\n', "crowd[0].agents.goal.then", "one point per exit"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\ngait = {cycles = ["crawl"]}\n',
     "crowd[0].agents.gait", "no clip 'crawl'"),
    ('[[crowd]]\nmodel = "p"\ncount = 1\n[crowd.agents]\n[[obstacles]]\nkind = "polygon"\npoints = [[0, 5], [1, 5]]\n',
     "obstacles[0].points", "at least 3"),
])
def test_scene_errors_name_the_key(tmp_path, text, where, what):
    with pytest.raises(SceneError) as e:
        read_scene(_scene(tmp_path, text))
    paths = [p.path for p in e.value.problems]
    assert where in paths, e.value.report()
    assert what in str(e.value.problems[paths.index(where)])


def test_scene_agents_are_deterministic():
    runs = []
    for _ in range(2):
        run = build(read_scene(SCENES / "procession.toml"))
        for f in range(45):
            run.world.step(1 / 30 if f else 0.0)
        runs.append(run.world.agent_state()["position"].tobytes())
    assert runs[0] == runs[1]


def test_cli_plots_trajectories(tmp_path):
    from oslecs.cli import main

    out = tmp_path / "paths.png"
    assert main(["trajectories", str(SCENES / "crossing.toml"), "--out", str(out), "--seconds", "2"]) == 0
    from PIL import Image

    img = np.asarray(Image.open(out).convert("L"))
    assert img.shape[0] > 200 and img.std() > 5  # a picture, not a blank page
    assert not list(tmp_path.glob(".*partial*"))

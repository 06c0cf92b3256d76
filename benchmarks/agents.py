"""Agents' avoidance at crowd scale (``oslecs bench --agents``): oslecs's grid + ORCA kernels against
RVO2 (through pyrvo, when installed) on the same crossing, and how close agents come.

The scene: N agents of radius 0.25 m on a jittered grid at 2 agents/m^2 in a square, the left
half walking to the mirror of their place on the right and the other way round (two groups
crossing head-on), preferred speed 1.3 m/s, max 2 m/s, dt = 1/30 s, neighbour distance 3 m,
10 neighbours, horizons 2 s (agents) and 1 s (obstacles), as in RVO2's own examples but denser.
"""

from __future__ import annotations

import time

import numpy as np

from .machine import machine

AGENT_SIZES = (1000, 10000, 100000)
RADIUS, SPEED, MAX_SPEED, DT = 0.25, 1.3, 2.0, 1 / 30
NEIGHBOUR_DISTANCE, MAX_NEIGHBOURS, HORIZON, OBSTACLE_HORIZON = 3.0, 10, 2.0, 1.0


def crossing(n: int, seed: int = 0):
    """``(start (n, 2), goal (n, 2))`` of the crossing at 2 agents/m^2."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    spacing = 1 / np.sqrt(2.0)
    k = np.arange(n)
    start = np.stack([k % side, k // side], 1) * spacing
    start = start - start.mean(axis=0) + rng.uniform(-0.08, 0.08, (n, 2))
    goal = start.copy()
    goal[:, 0] = -start[:, 0]
    return start, goal


def _overlap(pos, radius=RADIUS):
    """Share of agents whose nearest neighbour is closer than 95% of the radii sum, and the
    nearest centre distance over the radii sum (a grid query in numpy, independent of the kernels)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(pos).query(pos, k=2)
    ratio = d[:, 1] / (2 * radius)
    return float(np.mean(ratio < 0.95)), float(ratio.min())


def bench_oslecs(n: int, frames: int, warmup: int, seed: int) -> dict:
    from oslecs.agents import Point
    from oslecs.model import Model
    from oslecs.procedural import bone_mesh
    from oslecs.world import World

    from .workloads import humanoid_skeleton

    sk = humanoid_skeleton(19)
    model = Model("dot", sk, bone_mesh(sk), {})
    start, goal = crossing(n, seed)
    place = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    place[:, 0, 3], place[:, 2, 3] = start[:, 0], start[:, 1]
    world = World(layers=1)
    ids = world.spawn(model, n, placement=place)
    world.add_agents(ids, radius=RADIUS, speed=SPEED, max_speed=MAX_SPEED)
    world.set_avoidance(neighbour_distance=NEIGHBOUR_DISTANCE, max_neighbours=MAX_NEIGHBOURS, horizon=HORIZON,
                        obstacle_horizon=OBSTACLE_HORIZON)
    world.set_goals(ids, Point(goal))  # one point per agent
    samples = {"steer_agents": [], "avoid_agents": [], "move_agents": [], "drive_characters": []}
    for f in range(warmup + frames):
        t = {}
        world._step_agents(DT, t)  # the agents' frame alone (the tables' stages are not under test)
        if f >= warmup:
            for k in samples:
                samples[k].append(t.get(k, 0.0))
    pos = world.agent_state()["position"]
    share, closest = _overlap(pos)
    ms = {k: float(np.median(v) * 1e3) for k, v in samples.items()}
    return {"agents": n, "avoid_ms": ms["avoid_agents"], "steer_ms": ms["steer_agents"], "move_ms": ms["move_agents"],
            "drive_ms": ms["drive_characters"], "agents_frame_ms": float(sum(ms.values())),
            "avoid_us_per_agent": ms["avoid_agents"] * 1e3 / n, "overlapping_share": share, "closest_ratio": closest}


def bench_rvo2(n: int, frames: int, warmup: int, seed: int) -> dict | None:
    try:
        import pyrvo
    except ImportError:
        return None
    start, goal = crossing(n, seed)
    sim = pyrvo.RVOSimulator(DT, NEIGHBOUR_DISTANCE, MAX_NEIGHBOURS, HORIZON, OBSTACLE_HORIZON, RADIUS, MAX_SPEED)
    for p in start:
        sim.add_agent((float(p[0]), float(p[1])))
    step, pref = [], []
    for f in range(warmup + frames):
        t0 = time.perf_counter()
        for i in range(n):  # preferred velocities, one agent at a time (RVO2's interface)
            q = sim.get_agent_position(i)
            dx, dz = goal[i, 0] - q.x, goal[i, 1] - q.y
            d = max((dx * dx + dz * dz) ** 0.5, 1e-9)
            v = min(SPEED, d / 0.5)
            sim.set_agent_pref_velocity(i, (dx / d * v, dz / d * v))
        t1 = time.perf_counter()
        sim.do_step()
        t2 = time.perf_counter()
        if f >= warmup:
            pref.append(t1 - t0)
            step.append(t2 - t1)
    pos = np.array([[sim.get_agent_position(i).x, sim.get_agent_position(i).y] for i in range(n)])
    share, closest = _overlap(pos)
    return {"agents": n, "step_ms": float(np.median(step) * 1e3),
            "preferred_velocities_ms": float(np.median(pref) * 1e3),
            "step_us_per_agent": float(np.median(step) * 1e6 / n), "overlapping_share": share,
            "closest_ratio": closest}


def bench_agents(sizes=AGENT_SIZES, *, frames: int = 20, warmup: int = 3, seed: int = 0, rvo2: bool = True) -> dict:
    """Both implementations at each size, the same frames after the same warm-up, one after the
    other in one process; medians in ms."""
    rows = []
    for n in sizes:
        row = {"oslecs": bench_oslecs(n, frames, warmup, seed)}
        if rvo2:
            row["rvo2"] = bench_rvo2(n, frames, warmup, seed)
        rows.append(row)
    return {"benchmark": "agents", "machine": machine(), "frames": frames, "warmup": warmup,
            "scene": "crossing at 2 agents/m^2, radius 0.25 m, 1.3 m/s", "rows": rows}


def format_agents(report: dict) -> str:
    lines = ["| agents | oslecs avoid (grid + ORCA) ms | us/agent | agents' frame ms | RVO2 step ms | "
             "RVO2 us/agent | RVO2 preferred velocities from Python ms | overlapping (oslecs / RVO2) |",
             "|---:|---:|---:|---:|---:|---:|---:|---|"]
    for row in report["rows"]:
        o, r = row["oslecs"], row.get("rvo2")
        rv = (f"{r['step_ms']:.2f} | {r['step_us_per_agent']:.2f} | {r['preferred_velocities_ms']:.1f}" if r
              else "- | - | -")
        ov = f"{o['overlapping_share']:.2%} / " + (f"{r['overlapping_share']:.2%}" if r else "-")
        lines.append(f"| {o['agents']:,} | {o['avoid_ms']:.2f} | {o['avoid_us_per_agent']:.2f} | "
                     f"{o['agents_frame_ms']:.2f} | {rv} | {ov} |")
    return "\n".join(lines)


def foot_sliding(model, speeds=(0.8, 1.3, 2.0), *, seconds: float = 6.0, fps: float = 30.0, gait=None,
                 turn: bool = False, threshold: float = 0.012, window=None, plant: bool = False, ground=None,
                 frames: list | None = None, scale: float = 1.0) -> dict:
    """Planted-foot travel per metre walked (cm/m) of one agent of ``model`` (with its measured gait)
    walking from standstill toward a point at each preferred speed and stopping there: for each
    side, the lowest of its foot joints is planted in a frame where it is within ``threshold`` leg
    lengths of its lowest height over the walk, and stays so in the next; its horizontal travel
    over such frame pairs, summed over both sides, over the distance the agent walked. ``turn``:
    the point is off to the side, so the agent turns while it walks. ``window``: (start, stop)
    seconds measured (default: all). ``plant``: the feet are planted (:meth:`oslecs.World.plant_feet`).
    ``ground``: a height field walked over (heights are then taken over the ground under each
    joint). ``frames``: a list that receives each speed's ``(F, joints, 3)`` foot positions.
    ``scale``: the character's placement scale (model units to metres)."""
    from oslecs import locomotion
    from oslecs.agents import Point
    from oslecs.profile import model_profile
    from oslecs.world import World

    if gait is not None:
        model = gait.model
    else:
        model = locomotion.in_place(model)
        gait = locomotion.gait(model)
    prof = model_profile(model)
    sides = [[prof.roles[f"{s}_{r}"] for r in ("foot", "toe") if f"{s}_{r}" in prof.roles] for s in ("left", "right")]
    rest = model.skeleton.rest_world[:, :3, 3]
    up = np.asarray(prof.up)
    leg = float((rest[prof.roles["hips"]] - rest[sides[0][0]]) @ up) * scale
    out = {}
    for s in speeds:
        world = World(layers=3)
        world.set_ground(ground)
        ids = world.spawn(model, 1, placement=np.diag([scale, scale, scale, 1.0]))
        world.add_agents(ids, speed=s, gait=gait)
        if plant:
            world.plant_feet(ids)
        world.set_goals(ids, Point((s * seconds * 0.5, s * seconds) if turn else (0.0, s * seconds)))
        feet, walked = [], 0.0
        last = world.agent_state()["position"][0]
        for f in range(int(seconds * fps)):
            world.step(1 / fps if f else 0.0)
            m = world.joint_world_matrices(model)[0].astype(np.float64)
            feet.append([m[j, :3, 3] for j in sum(sides, [])])
            p = world.agent_state()["position"][0]
            walked += float(np.linalg.norm(p - last))
            last = p
        feet = np.asarray(feet)  # (F, joints, 3), world: y up
        if frames is not None:
            frames.append(feet)
        keep = None
        if window is not None:
            keep = np.zeros(len(feet), bool)
            keep[int(window[0] * fps): int(window[1] * fps)] = True
        slide = planted_travel(feet, [len(j) for j in sides], threshold * leg, ground=ground, keep=keep)
        out[f"{s:g}"] = {"speed": s, "walked_m": walked, "sliding_cm_per_m": 100 * slide / max(walked, 1e-9)}
    return out


def planted_travel(feet, sides, band: float, *, ground=None, keep=None) -> float:
    """Horizontal travel of planted feet: ``feet (F, joints, 3)`` world positions (y up), the joints
    of each side in turn, ``sides`` of them each (e.g. ankle and toe); per side, the lowest of its
    joints (over the ``ground``, a height field, if given) is planted in a frame where it is within
    ``band`` (world units) of its lowest height over the frames, and its travel is counted over
    each pair of frames where it is planted in both (and is the same joint); ``keep (F,) bool``:
    the frames counted. Summed over the sides."""
    feet = np.asarray(feet, np.float64)
    slide, k = 0.0, 0
    for n in sides:
        fj = feet[:, k: k + n]
        k += n
        hj = fj[..., 1] if ground is None else fj[..., 1] - ground.height(fj[..., 0], fj[..., 2])
        low = np.argmin(hj, axis=1)
        pos = fj[np.arange(len(fj)), low]
        h = hj[np.arange(len(fj)), low]
        planted = h <= h.min() + band
        if keep is not None:
            planted &= keep
        both = planted[:-1] & planted[1:] & (low[:-1] == low[1:])
        slide += float(np.sum(np.linalg.norm(np.diff(pos[:, [0, 2]], axis=0), axis=1)[both]))
    return slide

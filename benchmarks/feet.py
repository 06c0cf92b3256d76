"""Planted feet: foot sliding over whole walks with and without :meth:`oslecs.World.plant_feet`, and
the ``plant_feet`` stage's cost per character (``oslecs bench --feet``)."""

from __future__ import annotations

import time

import numpy as np

from .agents import foot_sliding
from .machine import machine
from .workloads import load_asset

FEET_SIZES = (1000, 10000)


def hills():
    """The benchmark's uneven ground: 20 x 20 m of hills up to 0.25 m with a 3% rise along +z."""
    from oslecs.ground import HeightField

    x = np.arange(-10, 41) * 0.5
    gx, gz = np.meshgrid(x, x)
    return HeightField(0.25 * np.sin(gx * 1.1) * np.cos(gz * 0.7) + 0.03 * gz, origin=(-5.0, -5.0), spacing=0.5)


def _characters():
    """``[(name, model, gait or None)]``: the procedural humanoid, and CesiumMan when the shared
    assets are there."""
    from oslecs import locomotion
    from oslecs.humanoid import humanoid

    out = [("procedural humanoid", humanoid(), None)]
    cesium = load_asset("gltf/khronos/CesiumMan.glb")
    if cesium is not None:
        model = locomotion.in_place(cesium)
        out.append(("CesiumMan", model, locomotion.gait(model, idle=None, cycles=["animation_0"])))
    return out


def sliding_table(seconds: float = 12.0, thresholds=(0.012, 0.03)) -> list:
    """Rows of foot sliding (cm/m; a foot counts as planted within each of ``thresholds`` leg lengths
    of its lowest height): whole walks from standstill to a point and stopping there, straight,
    turning and over :func:`hills`, without and with planted feet."""
    rows = []
    ground = hills()
    for name, model, gait in _characters():
        speeds = (0.5, 0.8, 1.3, 2.0) if gait is None else (0.5, 0.8, 1.2)
        cases = {"straight": {}, "turning": {"turn": True}, "hills": {"ground": ground}}
        for case, kw in cases.items():
            for plant in (False, True):
                for th in thresholds:
                    r = foot_sliding(model, speeds, seconds=seconds, gait=gait, plant=plant, threshold=th, **kw)
                    rows.append({"character": name, "walk": case, "planted": plant, "threshold": th,
                                 "cm_per_m": {k: round(v["sliding_cm_per_m"], 3) for k, v in r.items()},
                                 "walked_m": {k: round(v["walked_m"], 2) for k, v in r.items()}})
    return rows


def stage_cost(n: int, frames: int = 30, warmup: int = 10, ground=None) -> dict:
    """Median ms of the ``plant_feet`` stage and of forward kinematics for ``n`` humanoid agents
    walking across (a skeleton-only model: no skinning), every foot planted."""
    from oslecs import World, locomotion
    from oslecs.agents import Point
    from oslecs.humanoid import humanoid
    from oslecs.table import skeleton_only

    model = skeleton_only(locomotion.in_place(humanoid()))
    gait = locomotion.gait(model)
    side = int(np.ceil(np.sqrt(n)))
    place = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    place[:, 0, 3] = (np.arange(n) % side) * 1.2
    place[:, 2, 3] = (np.arange(n) // side) * 1.2
    world = World(layers=3)
    world.set_ground(ground)
    ids = world.spawn(model, n, placement=place)
    world.add_agents(ids, gait=gait, radius=0.3)
    world.plant_feet(ids)
    world.set_goals(ids, Point(np.stack([place[:, 0, 3], place[:, 2, 3] + 50.0], 1)))
    world.step(0.0)
    feet, fk = [], []
    for f in range(warmup + frames):
        t = {}
        world.step(1 / 30, timings=t)
        if f >= warmup:
            feet.append(t["plant_feet"])
            fk.append(t["local_to_model"])
    g = world.table(model).feet
    return {"characters": n, "ground": "hills" if ground is not None else "flat",
            "plant_feet_ms": float(np.median(feet) * 1e3), "fk_ms": float(np.median(fk) * 1e3),
            "plant_feet_us_per_character": float(np.median(feet) * 1e6 / n),
            "locked_share": float(np.mean(g.state == 1))}


def bench_feet(sizes=FEET_SIZES, *, frames: int = 30, warmup: int = 10, seconds: float = 12.0) -> dict:
    start = time.perf_counter()
    sliding = sliding_table(seconds)
    cost = [stage_cost(n, frames, warmup, ground) for n in sizes for ground in (None, hills())]
    return {"benchmark": "feet", "machine": machine(), "frames": frames, "warmup": warmup,
            "sliding": sliding, "stage": cost, "seconds": round(time.perf_counter() - start, 1)}


def format_feet(report: dict) -> str:
    lines = ["| character | walk | planted | band (leg lengths) | cm/m by speed (m/s) |", "|---|---|---|---:|---|"]
    for r in report["sliding"]:
        speeds = ", ".join(f"{k}: {v:.2f}" for k, v in r["cm_per_m"].items())
        lines.append(f"| {r['character']} | {r['walk']} | {'yes' if r['planted'] else 'no'} | {r['threshold']:g} | "
                     f"{speeds} |")
    lines += ["", "| characters | ground | plant_feet ms | us/character | FK ms | feet locked |",
              "|---:|---|---:|---:|---:|---:|"]
    for c in report["stage"]:
        lines.append(f"| {c['characters']:,} | {c['ground']} | {c['plant_feet_ms']:.2f} | "
                     f"{c['plant_feet_us_per_character']:.2f} | {c['fk_ms']:.2f} | {c['locked_share']:.0%} |")
    return "\n".join(lines)

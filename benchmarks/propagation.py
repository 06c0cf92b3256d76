"""Post-effect partial propagation against full forward kinematics (``oslecs bench --propagation``),
on synthetic humanoid skeletons of several sizes."""

from __future__ import annotations

import time

import numpy as np

from oslecs.model import Model
from oslecs.procedural import bone_mesh
from oslecs.random import Uniform
from oslecs.world import World
from systems.effects import apply_post_effects
from systems.local_to_model import local_to_model
from systems.schedule import FRAME

from .machine import machine
from .workloads import humanoid_skeleton, swaying_clip

PROPAGATION_JOINTS = (19, 31, 100)


def bench_propagation(joint_counts=PROPAGATION_JOINTS, *, characters=1000, frames=60, warmup=5, seed=0) -> dict:
    """Post-effect stage with partial propagation against the same effect followed by full FK.

    For each skeleton size, with one ``look_at`` post-effect per character on a joint high in the
    hierarchy (``Spine``: most joints below it) and on one low (``LeftLeg``: only the foot below),
    times ``apply_post_effects`` (effect + re-propagation to the joint's descendants) and the
    same kernel re-running forward kinematics over every other non-root joint (what the effect would cost
    without partial propagation), interleaved frame by frame after ``warmup`` frames. The pose is
    re-animated (untimed) before each measured call. Returns a JSON-ready dict of medians in ms.
    """
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    before_post = [s.run for s in FRAME if s.name not in ("apply_post_effects", "skin_meshes")]
    rows = []
    for nj in joint_counts:
        sk = humanoid_skeleton(nj)
        model = Model(f"humanoid{nj}", sk, bone_mesh(sk), {"sway": swaying_clip(nj, rng)})
        for where, joint in (("high", "Spine"), ("low", "LeftLeg")):
            world = World(layers=1)
            ids = world.spawn(model, characters, clip="sway", time=rng.uniform(0, 1, characters),
                              speed=rng.uniform(0.8, 1.2, characters))
            table = world.table(model)
            partial = world.add_effect(ids, "look_at", [joint], seed=seed, limit=45.0,
                                       target=(Uniform(-3, 3), 1.6, Uniform(2, 6)))
            j = int(partial.joints[0])
            # every joint but the effect's own and the root (placement @ local: not this kernel's job)
            others = np.array([d for d in range(nj) if d != j and sk.parents[d] >= 0], np.int32)
            full = replace(partial, descendant_start=np.array([0, len(others)], np.int32), descendants=others)
            samples = {"partial": [], "full": [], "local_to_model": []}
            diff = 0.0
            for f in range(warmup + frames):
                for stage in before_post:
                    stage(table, 1 / 30)
                t0 = time.perf_counter()
                local_to_model(table)
                t1 = time.perf_counter()
                table.effects = [partial]
                apply_post_effects(table)
                t2 = time.perf_counter()
                got = table.columns["world_matrices"][: table.count].copy() if f == warmup + frames - 1 else None
                local_to_model(table)
                table.effects = [full]
                t3 = time.perf_counter()
                apply_post_effects(table)
                t4 = time.perf_counter()
                if got is not None:
                    diff = float(np.abs(got - table.columns["world_matrices"][: table.count]).max())
                if f >= warmup:
                    samples["local_to_model"].append(t1 - t0)
                    samples["partial"].append(t2 - t1)
                    samples["full"].append(t4 - t3)
            med = {k: float(np.median(v) * 1e3) for k, v in samples.items()}
            rows.append({"joints": nj, "effect_joint": joint, "position": where,
                         "descendants": int(partial.descendant_start[-1]), "recomputed_full": len(others),
                         "partial_ms": med["partial"], "full_ms": med["full"],
                         "local_to_model_ms": med["local_to_model"],
                         "speedup": med["full"] / med["partial"] if med["partial"] > 0 else None,
                         "max_abs_difference": diff})
    return {"benchmark": "propagation", "characters": characters, "effect": "look_at", "frames": frames,
            "warmup": warmup, "machine": machine(), "propagation": rows}


def format_propagation(report: dict) -> str:
    head = ["joints", "effect at", "desc.", "partial ms", "full FK ms", "speedup", "local_to_model ms"]
    rows = [head] + [[str(r["joints"]), f"{r['effect_joint']} ({r['position']})", str(r["descendants"]),
                      f"{r['partial_ms']:.3f}", f"{r['full_ms']:.3f}",
                      f"{r['speedup']:.1f}x" if r["speedup"] else "-", f"{r['local_to_model_ms']:.3f}"]
                     for r in report["propagation"]]
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [f"post-effect propagation: {report['characters']} characters, one {report['effect']} each; "
             f"median ms per frame over {report['frames']} frames",
             "(partial: the effect's descendants only; full: every other non-root joint)"]
    for k, row in enumerate(rows):
        lines.append("  ".join(cell.rjust(w) for cell, w in zip(row, widths)))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)

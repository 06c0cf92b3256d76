"""The render benchmark (``oslecs bench --render``): a crowd's frame split into animation, culling,
skinning, vertex upload, draw, read-back and encoding, at several sizes and resolutions, with the
level-of-detail machinery off (full detail) and on, in one process.

Two views of one grid of characters (1.2 m apart, clips at random times): ``whole``, a fixed camera
that sees all of it (the case of issue 23's targets), and ``inside``, a camera among the crowd
that sees a part. "on" is what a scene run does by default: culled skinning and drawing
(:mod:`oslecs.culling`), mesh levels within PIXEL_ERROR (:mod:`oslecs.lod`) and impostors below
IMPOSTOR_BELOW_PX (:mod:`oslecs.impostors`); the last frame of "on" is compared with the same frame
of "off" (benchmarks/quality.py: SSIM, silhouette IoU, mean absolute error).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from oslecs.impostors import IMPOSTOR_BELOW_PX, IMPOSTOR_SHARE
from oslecs.lod import PIXEL_ERROR

from .machine import machine
from .workloads import load_asset

RENDER_SIZES = (100, 1000, 10000)
RESOLUTIONS = ((640, 360), (1280, 720))


def _model(levels: int = 4):
    """``(name, model with its mesh levels, clip)``: CesiumMan from the shared assets, else the
    procedural humanoid."""
    from oslecs.lod import with_mesh_levels

    model = load_asset("gltf/khronos/CesiumMan.glb")
    if model is not None:
        return "CesiumMan", with_mesh_levels(model, levels), next(iter(model.clips))
    from oslecs.humanoid import humanoid

    return "procedural humanoid", with_mesh_levels(humanoid(), levels), "walk"


def _world(model, clip, n, seed=0):
    from oslecs import World

    side = int(np.ceil(np.sqrt(n)))
    place = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    place[:, 0, 3] = (np.arange(n) % side - (side - 1) / 2) * 1.2
    place[:, 2, 3] = (np.arange(n) // side - (side - 1) / 2) * 1.2
    world = World()
    dur = model.clips[clip].duration
    ids = world.spawn(model, n, clip=clip, time=np.random.default_rng(seed).uniform(0, dur, n), placement=place)
    return world, ids, 1.2 * side


def _camera(view, extent):
    from oslecs.camera import Camera

    if view == "whole":  # as ../shared/acceptance/render_scale.py frames it
        return Camera(position=(0.0, 0.55 * extent, 1.1 * extent), target=(0.0, 0.0, 0.0), yfov_deg=45)
    return Camera(position=(0.0, 1.8, 6.0), target=(0.0, 1.0, -4.0), yfov_deg=50)


def bench_one(model, clip, n, resolution, view, lod, frames, warmup, *, pixel_error=PIXEL_ERROR,
              impostor_below_px=IMPOSTOR_BELOW_PX, impostor_share=IMPOSTOR_SHARE, keep=False, share_step=0.0,
              instanced=False) -> dict:
    """Medians (ms) of each phase of a frame for one configuration (``model`` with its mesh levels;
    "off" draws it without them); with ``keep``, the last frame and the frame without characters
    are returned too (``"frame"``, ``"empty"``)."""
    from oslecs.culling import ViewDetail
    from oslecs.render import Renderer
    from oslecs.video import open_writer

    if not lod:
        model = dataclasses.replace(model, levels=())
    world, ids, extent = _world(model, clip, n)
    if share_step:
        world.set_pose_sharing(ids, share_step)
        world.set_instanced_sharing(instanced)
    camera = _camera(view, extent)
    w, h = resolution
    aspect = w / h
    culling = ViewDetail(pixel_error=pixel_error, height=h, impostor_below_px=impostor_below_px or None,
                         impostor_share=impostor_share) if lod else None
    phases = {k: [] for k in ("animation", "skinning", "culling", "upload", "draw", "readback", "encoding")}
    culled, far = [], []
    with tempfile.TemporaryDirectory(prefix="oslecs-bench-") as tmp, \
            Renderer(w, h, culling=lod) as renderer, open_writer(Path(tmp) / "out.mp4", fps=30, size=(w, h)) as out:
        world.step(0.0)
        for f in range(warmup + frames):
            stages = {}
            t0 = time.perf_counter()
            if culling is not None:
                culling.before(world, camera, aspect)
            t1 = time.perf_counter()
            world.step(1 / 30, timings=stages)
            t2 = time.perf_counter()
            if culling is not None:
                culling.after(world, camera, aspect)
            t3 = time.perf_counter()
            frame = renderer.render(world, camera)
            t4 = time.perf_counter()
            out.write(frame)
            t5 = time.perf_counter()
            if f < warmup:
                continue
            lt = renderer.last_timings
            skin = stages.get("skin_meshes", 0.0)
            phases["animation"].append(t2 - t1 - skin)
            phases["skinning"].append(skin)
            phases["culling"].append((t1 - t0) + (t3 - t2) if culling is not None else 0.0)
            phases["upload"].append(lt["upload_ms"] / 1e3)
            phases["draw"].append(lt["draw_ms"] / 1e3)
            phases["readback"].append(lt["readback_ms"] / 1e3)
            phases["encoding"].append(t5 - t4)
            culled.append(lt["culled"])
            far.append(lt["impostors"])
        if keep:
            kept = {"frame": frame, "empty": renderer.render(world, camera, characters=False)}
    row = {k: float(np.median(v) * 1e3) for k, v in phases.items()}
    row.update(characters=n, resolution=f"{w}x{h}", view=view, lod="on" if lod else "off",
               total_ms=float(sum(row.values())), drawn=int(n - np.median(culled)), impostors=int(np.median(far)),
               levels=culling.level_counts.get(model.name, []) if culling is not None else [])
    if keep:
        row.update(kept)
    return row


def bench_render(sizes=RENDER_SIZES, resolutions=RESOLUTIONS, views=("whole", "inside"), *, frames: int = 3,
                 warmup: int = 1) -> dict:
    from .quality import frame_quality

    name, model, clip = _model()
    rows = []
    for n in sizes:
        for res in resolutions:
            for view in views:
                off = bench_one(model, clip, n, res, view, False, frames, warmup, keep=True)
                on = bench_one(model, clip, n, res, view, True, frames, warmup, keep=True)
                on.update(frame_quality(off["frame"], on["frame"], off["empty"]))  # the same frame of each
                for row in (off, on):
                    del row["frame"], row["empty"]
                    rows.append(row)
                print(f"  {n:>6} {res[0]}x{res[1]} {view:>6}: off {off['total_ms']:.0f} ms, on {on['total_ms']:.0f} "
                      f"ms (SSIM {on['ssim']:.3f}, IoU {on['iou']:.3f})", flush=True)
    sharing = []  # pose sharing (0.1 s) with and without instanced drawing, LOD on
    n, res = max(sizes), resolutions[-1]
    for instanced in (False, True):
        row = bench_one(model, clip, n, res, "whole", True, frames, warmup, share_step=0.1, instanced=instanced)
        row["instanced"] = instanced
        sharing.append(row)
        print(f"  {n:>6} {res[0]}x{res[1]}  whole, poses shared, instanced {instanced}: {row['total_ms']:.0f} ms",
              flush=True)
    return {"benchmark": "render", "machine": machine(), "model": name, "clip": clip, "frames": frames,
            "warmup": warmup, "pixel_error": PIXEL_ERROR, "impostor_below_px": IMPOSTOR_BELOW_PX,
            "impostor_share": IMPOSTOR_SHARE, "rows": rows,
            "sharing": sharing}


def format_render(report: dict) -> str:
    lines = [f"{report['model']}, median of {report['frames']} frames after {report['warmup']}; ms per frame", "",
             "| characters | resolution | view | LOD | drawn | impostors | animation | skinning | culling | upload | "
             "draw | read-back | encoding | total | speed-up | SSIM | IoU | MAE |",
             "|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    off = {}
    for r in report["rows"]:
        key = (r["characters"], r["resolution"], r["view"])
        if r["lod"] == "off":
            off[key] = r["total_ms"]
        speed = f"{off[key] / r['total_ms']:.2f}x" if r["lod"] == "on" and key in off else ""
        quality = (f"{r['ssim']:.3f} | {r['iou']:.3f} | {r['mae']:.2f}" if "ssim" in r else " | | ")
        lines.append(f"| {r['characters']:,} | {r['resolution']} | {r['view']} | {r['lod']} | {r['drawn']:,} | "
                     f"{r.get('impostors', 0):,} | {r['animation']:.1f} | {r['skinning']:.1f} | {r['culling']:.1f} | "
                     f"{r['upload']:.1f} | {r['draw']:.1f} | {r['readback']:.1f} | {r['encoding']:.1f} | "
                     f"{r['total_ms']:.1f} | {speed} | {quality} |")
    if report.get("sharing"):
        lines += ["", "Pose sharing (share_step 0.1 s, LOD on, whole view): followers skinned, or drawn instanced "
                      "from their leader's mesh", "",
                  "| characters | resolution | instanced | animation | skinning | upload | draw | total |",
                  "|---:|---|---|---:|---:|---:|---:|---:|"]
        for r in report["sharing"]:
            lines.append(f"| {r['characters']:,} | {r['resolution']} | {'yes' if r['instanced'] else 'no'} | "
                         f"{r['animation']:.1f} | {r['skinning']:.1f} | {r['upload']:.1f} | {r['draw']:.1f} | "
                         f"{r['total_ms']:.1f} |")
    return "\n".join(lines)

"""Agents' trajectories of a scene, simulated without rendering, and their plot (matplotlib):
``oslecs trajectories SCENE --out paths.png``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import interrupts
from .errors import ApiError


def simulate(scene, seconds: float | None = None) -> dict:
    """``{"time": (F,), "position": (F, A, 2), "group": (A,), "entity": (A,)}`` of the scene's agents,
    stepped at the scene's frame rate for ``seconds`` (default: the scene's duration)."""
    from .runner import build

    run = build(scene)
    world = run.world
    if world.agents.count == 0:
        raise ApiError(f"{scene.path}: the scene has no agents (no [crowd.agents] section)")
    fps = scene.output["fps"]
    seconds = scene.output["duration"] if seconds is None else float(seconds)
    frames = max(int(round(seconds * fps)), 1)
    entity = world.agent_state()["entity"]
    group = np.full(len(entity), -1)
    for gi, g in enumerate(run.groups):
        group[np.isin(entity, g.ids)] = gi
    out = np.zeros((frames, len(entity), 2))
    for f in range(frames):
        interrupts.check()
        world.step(1 / fps if f else 0.0)
        out[f] = world.agent_state()["position"]
    return {"time": np.arange(frames) / fps, "position": out, "group": group, "entity": entity}


def plot(scene, out: str | os.PathLike, seconds: float | None = None) -> Path:
    """Draw the agents' paths over the obstacles into the image ``out`` (PNG, SVG or PDF)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ApiError("trajectories: plotting needs matplotlib (pip install 'oslecs[bench]')") from None
    from .agents import Circle
    from .scene_agents import scene_obstacles
    from .video import partial_path

    out = Path(out)
    if out.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ApiError(f"{out}: expected a .png, .svg or .pdf file")
    data = simulate(scene, seconds)
    fig, ax = plt.subplots(figsize=(9, 7), dpi=110)
    ground = scene.ground
    if ground is not None:  # the height field's contours under the paths
        x0, z0, x1, z1 = ground.extent
        gx, gz = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(z0, z1, 120))
        lines = ax.contour(gx, gz, ground.height(gx, gz), levels=10, colors="0.7", linewidths=0.6)
        ax.clabel(lines, fontsize=6, fmt="%.1f m")
    for o in scene_obstacles(scene.data):
        if isinstance(o, Circle):
            ax.add_patch(plt.Circle(o.center, o.radius, color="0.55"))
        else:
            for a, b in o.pieces()[:, :4].reshape(-1, 2, 2):
                ax.plot([a[0], b[0]], [a[1], b[1]], color="0.35", lw=2.5, solid_capstyle="round")
    colours = plt.get_cmap("tab10")
    pos = data["position"]
    for gi in np.unique(data["group"]):
        sel = np.flatnonzero(data["group"] == gi)
        c = colours(int(gi) % 10)
        for a in sel:
            ax.plot(pos[:, a, 0], pos[:, a, 1], color=c, lw=0.7, alpha=0.8)
        ax.scatter(pos[0, sel, 0], pos[0, sel, 1], s=8, color=c, label=f"crowd[{gi}] start")
        ax.scatter(pos[-1, sel, 0], pos[-1, sel, 1], s=14, marker="x", color=c)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.invert_yaxis()  # seen from above with +x to the right: +z points down the page
    ax.set_title(f"{scene.data['scene']['name'] or scene.path.name}: {pos.shape[1]} agents over "
                 f"{data['time'][-1]:.1f} s (x: where they are at the end)")
    ax.legend(loc="best", fontsize=8)
    tmp = partial_path(out)
    try:
        fig.savefig(tmp, format=out.suffix[1:].lower(), bbox_inches="tight")
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return out

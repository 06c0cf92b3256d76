"""A scene's agents: its ``[[obstacles]]`` and ``[avoidance]`` area as :mod:`oslecs.agents` obstacles,
each group's ``[crowd.agents]`` goal as a goal object, and the checks that need no file (agents
and goals inside obstacles or outside the area, agents overlapping where they start)."""

from __future__ import annotations

import numpy as np

from .agents import Circle, Exits, Path, Point, Polygon, Rectangle, Waypoints, Wall, Wander, first_obstacle
from .placement import positions
from .random import derive_seed, draw_value
from .schema import Problem

#: Default reach (metres) per goal kind, as the goal classes have it.
_REACH = {"point": 0.5, "offset": 0.5, "waypoints": 0.8, "path": 0.8, "wander": 0.6, "exits": 0.6}


def group_seed(data: dict, gi: int) -> int:
    g = data["crowd"][gi]
    return g["seed"] if g["seed"] is not None else derive_seed(data["scene"]["seed"], "crowd", gi)


def scene_obstacles(data: dict) -> list:
    """The scene's obstacles (in the order of ``[[obstacles]]``), then the walls of the walkable area."""
    out = []
    for o in data["obstacles"]:
        if o["kind"] == "circle":
            out.append(Circle(tuple(o["center"]), o["radius"]))
        elif o["kind"] == "rectangle":
            out.append(Rectangle(tuple(o["center"]), tuple(o["size"]), o["angle"]))
        elif o["kind"] == "polygon":
            out.append(Polygon(tuple(map(tuple, o["points"]))))
        else:
            out.append(Wall(tuple(map(tuple, o["points"])), o["thickness"]))
    area = data["avoidance"]["area"]
    if area is not None:
        x0, z0, x1, z1 = area
        out.append(Wall(((x0, z0), (x1, z0), (x1, z1), (x0, z1), (x0, z0))))
    return out


def goal_of(spec: dict, start: np.ndarray | None = None):
    """The goal object of a validated ``[crowd.agents.goal]`` (None for kind "none"); ``start``
    ``(n, 2)``: where the agents start (for kind "offset")."""
    kind = spec["kind"]
    if kind == "none":
        return None
    reach = spec["reach"] if spec["reach"] is not None else _REACH[kind]
    if kind == "offset":
        return Point(np.asarray(start, np.float64) + spec["by"], reach)
    if kind == "point":
        return Point(tuple(spec["at"]), reach)
    if kind == "waypoints":
        return Waypoints(tuple(map(tuple, spec["points"])), spec["loop"], reach)
    if kind == "path":
        return Path(tuple(map(tuple, spec["points"])), spec["width"], spec["lookahead"], reach)
    if kind == "wander":
        return Wander(tuple(spec["area"]), reach)
    return Exits(tuple(map(tuple, spec["exits"])), None if spec["then"] is None else tuple(map(tuple, spec["then"])),
                 reach)


def goal_seed(spec: dict, seed: int) -> int:
    return spec["seed"] if spec["seed"] is not None else derive_seed(seed, "goal")


def agent_radii(g: dict, seed: int, n: int) -> np.ndarray:
    return draw_value(g["agents"]["radius"], seed, "agents.radius", np.arange(n, dtype=np.int64))[:, 0]


def _goal_points(spec: dict) -> list:
    """``[(key, point)]`` of a goal's points that must be walkable."""
    kind = spec["kind"]
    if kind == "point":
        return [("at", spec["at"])]
    if kind in ("waypoints", "path"):
        return [(f"points[{k}]", p) for k, p in enumerate(spec["points"])]
    if kind == "wander":
        x0, z0, x1, z1 = spec["area"]
        return [("area", [x0, z0]), ("area", [x1, z1])]
    if kind == "exits":
        return [(f"exits[{k}]", p) for k, p in enumerate(spec["exits"])] + \
               [(f"then[{k}]", p) for k, p in enumerate(spec["then"] or [])]
    return []


def check_agents(data: dict, problems: list) -> None:
    """Agents and goals in walls or outside the area, and agents that overlap where they start."""
    groups = [(gi, g) for gi, g in enumerate(data["crowd"]) if g.get("agents") is not None and g["count"] > 0]
    if not groups:
        return
    area = data["avoidance"]["area"]
    n_scene = len(data["obstacles"])
    obstacles = scene_obstacles(data)[:n_scene]  # the area's wall aside: outside the area is what matters

    def where(k):
        return f"obstacles[{k}]" if k < n_scene else "avoidance.area"

    def blocked(p, margin):
        p = np.asarray(p, np.float64).reshape(-1, 2)
        hit = first_obstacle(obstacles, p, margin)
        if area is not None:
            out = (p[:, 0] < area[0]) | (p[:, 0] > area[2]) | (p[:, 1] < area[1]) | (p[:, 1] > area[3])
            hit[(hit < 0) & out] = n_scene
        return hit

    everyone, radii, owner = [], [], []
    for gi, g in groups:
        seed = group_seed(data, gi)
        n = g["count"]
        pos = positions(g["placement"], n, seed, np.arange(n, dtype=np.int64))[:, [0, 2]]
        r = agent_radii(g, seed, n)
        hit = blocked(pos, r)
        if np.any(hit >= 0):
            k = int(np.argmax(hit >= 0))
            what = ("outside the walkable area" if hit[k] == n_scene
                    else f"inside (or within its radius of) {where(hit[k])}")
            problems.append(Problem(f"crowd[{gi}].placement", f"{int(np.sum(hit >= 0))} of the group's agents start "
                                                              f"{what} (the first: character {k} at "
                                                              f"{np.round(pos[k], 2).tolist()})"))
        spec = g["agents"]["goal"]
        if spec["kind"] == "offset":
            h = blocked(pos + spec["by"], np.zeros(n))
            if np.any(h >= 0):
                k = int(np.argmax(h >= 0))
                what = "outside the walkable area (avoidance.area)" if h[k] == n_scene else f"inside {where(h[k])}"
                problems.append(Problem(f"crowd[{gi}].agents.goal.by", f"{int(np.sum(h >= 0))} agents' goals are "
                                        f"{what} (the first: character {k}'s, "
                                        f"{np.round(pos[k] + spec['by'], 2).tolist()})"))
        for key, p in _goal_points(spec):
            h = blocked([p], np.zeros(1))[0]
            if h >= 0:
                what = "outside the walkable area (avoidance.area)" if h == n_scene else f"inside {where(h)}"
                problems.append(Problem(f"crowd[{gi}].agents.goal.{key}", f"the goal point {p} is {what}"))
        everyone.append(pos)
        radii.append(r)
        owner.extend((gi, k) for k in range(n))
    pos, r = np.concatenate(everyone), np.concatenate(radii)
    if len(pos) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(pos).query_pairs(2 * float(r.max()), output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            bad = pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]] - 1e-9]
            if len(bad):
                (ga, ka), (gb, kb) = owner[bad[0, 0]], owner[bad[0, 1]]
                dist = float(np.linalg.norm(pos[bad[0, 0]] - pos[bad[0, 1]]))
                problems.append(Problem(f"crowd[{ga}].placement",
                                        f"{len(bad)} pair(s) of agents overlap where they start (the first: character "
                                        f"{ka} and character {kb} of crowd[{gb}], {dist:.2f} m apart, radii "
                                        f"{r[bad[0, 0]]:.2f} + {r[bad[0, 1]]:.2f}): space them further apart "
                                        "(min_spacing, spacing) or make the radius smaller"))


def _ear_clip(poly: np.ndarray) -> np.ndarray:
    """Triangles ``(T, 3)`` of a simple polygon ``(n, 2)`` (ear clipping, O(n^2): obstacles are small)."""
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    idx = list(range(len(poly))) if area > 0 else list(range(len(poly)))[::-1]
    tris = []

    def cross(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    guard = 0
    while len(idx) > 3 and guard < 10 * len(poly) ** 2:
        guard += 1
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 0:
                continue
            if any(cross(a, b, poly[j]) > 0 and cross(b, c, poly[j]) > 0 and cross(c, a, poly[j]) > 0
                   for j in idx if j not in (i0, i1, i2)):
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:
            break
    if len(idx) == 3:
        tris.append(tuple(idx))
    return np.asarray(tris, np.int64).reshape(-1, 3)


def _prism(poly: np.ndarray, height: float):
    """A trimesh of the polygon (x, z) extruded from y = 0 to ``height``."""
    import trimesh

    n = len(poly)
    tris = _ear_clip(poly)
    bottom = np.column_stack([poly[:, 0], np.zeros(n), poly[:, 1]])
    top = bottom + [0.0, height, 0.0]
    verts = np.concatenate([bottom, top])
    faces = [tris[:, ::-1] + n, tris]  # top (up, in x-z with y up: reversed), bottom
    for i in range(n):
        j = (i + 1) % n
        faces.append(np.array([[i, j, j + n], [i, j + n, i + n]]))
    mesh = trimesh.Trimesh(verts, np.concatenate(faces), process=True)
    mesh.fix_normals()
    return mesh


def obstacle_meshes(data: dict) -> list:
    """``[(trimesh, rgb)]`` to draw each ``[[obstacles]]`` entry of height > 0 with."""
    import trimesh

    out = []
    for o, shape in zip(data["obstacles"], scene_obstacles(data), strict=False):
        h = o["height"]
        if h <= 0:
            continue
        if o["kind"] == "circle":
            mesh = trimesh.creation.cylinder(radius=o["radius"], height=h, sections=32)
            mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
            mesh.apply_translation([o["center"][0], h / 2, o["center"][1]])
        elif o["kind"] == "wall":
            parts = []
            p = np.asarray(o["points"], np.float64)
            t = max(o["thickness"], 0.02)
            for a, b in zip(p[:-1], p[1:]):
                d = b - a
                # a box per segment, as long as the segment plus the thickness (corners closed)
                length = float(np.hypot(*d)) + t
                box = trimesh.creation.box([length, h, t])
                ang = np.arctan2(-d[1], d[0])  # +x turned about +y onto (d_x, d_z)
                box.apply_transform(trimesh.transformations.rotation_matrix(ang, [0, 1, 0]))
                mid = (a + b) / 2
                box.apply_translation([mid[0], h / 2, mid[1]])
                parts.append(box)
            mesh = trimesh.util.concatenate(parts)
        else:
            poly = shape.polygon().corners() if o["kind"] == "rectangle" else shape.corners()
            mesh = _prism(poly, h)
        out.append((mesh, o["color"]))
    return out

"""Run a scene: build its world, play its actions, move its camera, render and encode every frame."""

from __future__ import annotations

import logging
import math
import os
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import interrupts
from .errors import ApiError
from .placement import UP_ROTATIONS, headings, placement_matrices, positions
from .random import Pick, derive_seed, draw_value, uniform01
from .scene import Scene
from .world import World

_log = logging.getLogger(__name__)


_seed = derive_seed


def draw(value, seed, stream, keys) -> np.ndarray:
    """Per-character values ``(n,)`` of a scene number or distribution (as validated: a float or
    an oslecs.random distribution)."""
    return draw_value(value, seed, stream, keys)[:, 0]


@dataclass
class Group:
    model: object
    ids: np.ndarray
    spec: dict
    seed: int
    velocity: np.ndarray | None = None  # (n,) m/s at playback speed 1, or None
    direction: np.ndarray | None = None  # (n, 3) unit heading on the ground


@dataclass
class Carried:
    """Props of one ``[[crowd.attachments]]`` entry: who carries which, on what joint, with what offset."""

    group: int  # index of the carrying crowd group
    model: object  # the prop model
    props: np.ndarray  # (m,) prop entity ids
    parents: np.ndarray  # (m,) carrier entity ids
    joint: str
    offset: np.ndarray  # (4, 4) in the carrier joint's frame (carrier units), as given to World.attach


@dataclass
class Run:
    """A scene turned into a world: its groups, timed actions and per-character tints."""

    scene: Scene
    world: World
    groups: list
    events: list = field(default_factory=list)  # (time, model, ids, action spec, mask), sorted by time
    tints: dict = field(default_factory=dict)  # model -> (ids, (n, 3) rgb)
    centre: np.ndarray = None
    extent: float = 1.0
    carried: list = field(default_factory=list)  # Carried, one per [[crowd.attachments]] with carriers

    def travel(self, dt: float) -> None:
        """Move travelling characters forward along their facing (in-place cycles walk over the ground)."""
        for g in self.groups:
            if g.velocity is None:
                continue
            world = self.world
            alive = world.alive(g.ids)
            ids = g.ids[alive]
            if not len(ids):
                continue
            speed = world.layer_state(ids, 0)["speed"]
            step = g.direction[alive] * (g.velocity[alive] * speed * dt)[:, None]
            ground = world.ground
            if ground is not None:  # over a height field they walk up and down it
                at = world.placements(g.model)[world.rows(ids), :3, 3].astype(np.float64)
                step[:, 1] = (ground.height(at[:, 0] + step[:, 0], at[:, 2] + step[:, 2]) -
                              ground.height(at[:, 0], at[:, 2]))
            world.move(ids, step)

    def fire_actions(self, now: float) -> None:
        """Start every action whose time has come (they start between frames)."""
        while self.events and self.events[0][0] <= now + 1e-9:
            _, _, ids, act, mask = self.events.pop(0)
            alive = ids[self.world.alive(ids)]
            if len(alive):
                self.world.play(alive, act["clip"], mask=mask, blend=act["blend"], weight=act["weight"],
                                speed=act["speed"], fade_in=act["fade_in"], fade_out=act["fade_out"])


def _mask(model, spec, clip_name):
    return None if spec is None else spec.build(model, clip_name)


def attachment_offset(spec: dict, carrier_scale: float, prop_scale: float, prop_up: str) -> np.ndarray:
    """``(4, 4)`` offset of a ``[[crowd.attachments]]`` entry in the carrier joint's frame.

    ``S(1 / carrier_scale) @ T(offset) @ Rz @ Ry @ Rx @ S(scale x prop_scale) @ R_up(prop)``: the
    carrier's joint matrices carry its model scale, which the first factor undoes, so the offset is
    in metres and the prop keeps its own model's scale and up axis.
    """
    rx, ry, rz = (math.radians(a) for a in spec["rotation"])
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    rot = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]]) @ np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
           @ np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    out = np.eye(4)
    out[:3, :3] = rot @ (spec["scale"] * prop_scale * UP_ROTATIONS[prop_up]) / carrier_scale
    out[:3, 3] = np.asarray(spec["offset"]) / carrier_scale
    return out


def _attach_props(run: Run, gi: int, g: dict, ids: np.ndarray, seed: int, keys: np.ndarray) -> None:
    """Spawn and attach the props of group ``gi``'s ``[[crowd.attachments]]`` (carriers by seeded choice)."""
    data, world = run.scene.data, run.world
    carrier_spec = data["models"][g["model"]]
    for k, att in enumerate(g["attachments"]):
        aseed = att["seed"] if att["seed"] is not None else _seed(seed, "attachment", k)
        chosen = uniform01(aseed, "carrier", keys) < att["fraction"]
        if not chosen.any():
            continue
        model = run.scene.models[att["model"]]
        spec = data["models"][att["model"]]
        pkeys = keys[chosen]
        props = world.spawn(model, len(pkeys), clip=att["clip"], time=draw(att["time"], aseed, "time", pkeys),
                            speed=draw(att["speed"], aseed, "speed", pkeys))
        offset = attachment_offset(att, carrier_spec["scale"], spec["scale"], spec["up"])
        world.attach(props, ids[chosen], att["joint"], offset)
        rgb = np.asarray(att["tint"] or [1.0, 1.0, 1.0])[:3] * np.asarray(spec["tint"] or [1.0, 1.0, 1.0])[:3]
        prev_ids, prev_rgb = run.tints.get(model, (np.zeros(0, np.int64), np.zeros((0, 3))))
        run.tints[model] = (np.concatenate([prev_ids, props]), np.concatenate([prev_rgb, np.tile(rgb, (len(props), 1))]))
        run.carried.append(Carried(gi, model, props, ids[chosen], att["joint"], offset))


def _obstacles(run: Run) -> None:
    """The scene's obstacles and avoidance settings into the world; the drawn ones as static props."""
    from .props import prop_from_mesh
    from .scene_agents import obstacle_meshes, scene_obstacles

    data, world = run.scene.data, run.world
    world.set_obstacles(scene_obstacles(data))
    settings = {k: v for k, v in data["avoidance"].items() if k != "area"}
    world.set_avoidance(**settings)
    for k, (mesh, rgb) in enumerate(obstacle_meshes(data)):
        model = prop_from_mesh(mesh, name=f"obstacle{k}")
        ids = world.spawn(model, 1)
        run.tints[model] = (ids, np.asarray([rgb[:3]], np.float64))


def _ground(run: Run) -> None:
    """The scene's height field into the world, drawn as a static prop."""
    from .props import prop_from_mesh

    ground = run.scene.ground
    run.world.set_ground(ground)
    spec = run.scene.data["ground"]
    if ground is not None and spec["enabled"]:
        model = prop_from_mesh(ground.mesh(subdivide=2), name="ground")
        ids = run.world.spawn(model, 1)
        run.tints[model] = (ids, np.asarray([spec["color"][:3]], np.float64))


def _plant_feet(run: Run, g: dict, model, ids: np.ndarray) -> None:
    """``[crowd.feet]``: plant the group's feet (by "auto": agents with a gait, or over a height field,
    where the model's legs are found)."""
    feet = g["feet"]
    plant = feet["plant"]
    auto = plant == "auto"
    if auto:
        moving = g["agents"] is not None and getattr(run.world.table(model), "gait", None) is not None
        plant = moving or run.scene.ground is not None
    if plant:
        try:
            run.world.plant_feet(ids, lock=feet["lock"], tilt=feet["tilt"], pelvis=feet["pelvis"], legs=feet["legs"])
        except ApiError:
            if not (auto and not feet["legs"]):
                raise
            # no humanoid legs found: "auto" leaves them be


def _make_agents(run: Run, gi: int, g: dict, ids: np.ndarray, seed: int, keys: np.ndarray) -> None:
    from .scene_agents import agent_radii, goal_of, goal_seed

    a = g["agents"]
    n = len(ids)
    kwargs = {}
    if a["max_speed"] is not None:
        kwargs["max_speed"] = draw(a["max_speed"], seed, "agents.max_speed", keys)
    speed = draw(a["speed"], seed, "agents.speed", keys)
    if "max_speed" in kwargs:
        kwargs["max_speed"] = np.maximum(kwargs["max_speed"], speed)
    run.world.add_agents(ids, radius=agent_radii(g, seed, n), speed=speed, max_accel=a["max_accel"],
                         turn_rate=a["turn_rate"], gait=run.scene.gaits.get(gi), **kwargs)
    start = run.world.agent_state(ids)["position"]
    goal = goal_of(a["goal"], start)
    if goal is not None:
        run.world.set_goals(ids, goal, seed=goal_seed(a["goal"], seed))


def build(scene: Scene, effect_kinds=None, *, max_memory: int | None = None) -> Run:
    """Spawn every group of ``scene`` into a fresh World (deterministic for a given scene and seed);
    a scene that does not fit in ``max_memory`` (default: the memory available) is refused first."""
    check_resources(scene, max_memory=max_memory)
    data = scene.data
    world = World(max_memory=max_memory)
    for kind in {**scene.effect_kinds, **(effect_kinds or {})}.values():
        world.register_effect(kind)
    scene_seed = data["scene"]["seed"]
    groups, events, all_pos = [], [], []
    tints = {}
    run = Run(scene, world, groups, events, tints)
    _ground(run)
    agents = any(g["agents"] is not None for g in data["crowd"])
    if agents:
        _obstacles(run)
    for gi, g in enumerate(data["crowd"]):
        model = scene.agent_models[g["model"]] if g["agents"] is not None else scene.models[g["model"]]
        mspec = data["models"][g["model"]]
        seed = g["seed"] if g["seed"] is not None else _seed(scene_seed, "crowd", gi)
        n = g["count"]
        keys = np.arange(n, dtype=np.int64)
        pos = positions(g["placement"], n, seed, keys)
        head = headings(g["facing"], g["placement"], pos, seed, keys)
        place = placement_matrices(pos, head, mspec["scale"], mspec["up"])
        if scene.ground is not None:  # standing on the height field
            place[:, 1, 3] += scene.ground.height(place[:, 0, 3], place[:, 2, 3])
        all_pos.append(pos)
        if isinstance(g["clip"], Pick):
            clips = g["clip"].draw(seed, "clip", keys)
        else:
            clips = [g["clip"]] * n
        ids = world.spawn(model, n, clip=None, time=draw(g["time"], seed, "time", keys),
                          speed=draw(g["speed"], seed, "speed", keys), mode=g["mode"], placement=place)
        if n == 0:  # an empty group (count = 0): nothing to set up
            groups.append(Group(model, ids, g, seed))
            continue
        for name in sorted({c for c in clips if c is not None}):
            sel = np.array([c == name for c in clips])
            world.set_layer(ids[sel], 0, clip=name)
        if g["morph"]:
            world.set_morph_weights(ids, {name: draw(w, seed, f"morph.{name}", keys) for name, w in g["morph"].items()})
        loco = g["locomotion"]
        first_free = 1
        if loco["clips"]:
            value = draw(loco["value"], seed, "locomotion", keys)
            for k, name in enumerate(loco["clips"]):
                world.set_layer(ids, k, clip=name, sync=0, mode="loop", time=0.0 if k else None)
            world.blend_by(ids, value, layers=range(len(loco["clips"])), points=loco["points"])
            first_free = len(loco["clips"])
        for k, layer in enumerate(g["layers"]):
            world.set_layer(ids, k + first_free, clip=layer["clip"], weight=draw(layer["weight"], seed, f"layer{k}.weight", keys),
                            time=draw(layer["time"], seed, f"layer{k}.time", keys),
                            speed=draw(layer["speed"], seed, f"layer{k}.speed", keys), mode=layer["mode"],
                            blend=layer["blend"], mask=_mask(model, layer["mask"], layer["clip"]), sync=layer["sync"])
        if g["layers"] and any(layer["sync"] is not None for layer in g["layers"]):
            first = next(layer["sync"] for layer in g["layers"] if layer["sync"] is not None)
            world.set_layer(ids, 0, sync=first)
        for k, act in enumerate(g["actions"]):
            chosen = uniform01(seed, f"action{k}.pick", keys) < act["fraction"]
            at = draw(act["at"], seed, f"action{k}.at", keys)
            mask = _mask(model, act["mask"], act["clip"])
            for t in np.unique(at[chosen]):
                events.append((float(t), model, ids[chosen & (at == t)], act, mask))
        for k, eff in enumerate(g["effects"]):
            joints = eff["joints"]
            if eff["subtree"] is not None:
                from .effects import subtree

                joints = subtree(model.skeleton, eff["subtree"])
            params = dict(eff["params"])
            eseed = eff["seed"] if eff["seed"] is not None else _seed(seed, "effect", k)
            world.add_effect(ids, eff["kind"], joints, seed=eseed, keys=keys, **params)
        base = np.asarray(mspec["tint"] or [1.0, 1.0, 1.0])[:3]
        if isinstance(g["tint"], Pick):
            rgb = np.asarray(g["tint"].draw(seed, "tint", keys), dtype=np.float64)[:, :3] * base
        else:
            rgb = np.tile(np.asarray(g["tint"] or [1.0, 1.0, 1.0])[:3] * base, (n, 1))
        if g["tint_jitter"] > 0:
            rgb = rgb * (1.0 + g["tint_jitter"] * (2 * uniform01(seed, "tint_jitter", keys) - 1))[:, None]
        prev_ids, prev_rgb = tints.get(model, (np.zeros(0, np.int64), np.zeros((0, 3))))
        tints[model] = (np.concatenate([prev_ids, ids]), np.concatenate([prev_rgb, np.clip(rgb, 0, 1)]))
        velocity = draw(g["travel"], seed, "travel", keys)
        direction = np.stack([np.sin(head), np.zeros(n), np.cos(head)], axis=1)
        groups.append(Group(model, ids, g, seed, velocity if np.any(velocity != 0) else None, direction))
        if g["agents"] is not None:
            _make_agents(run, gi, g, ids, seed, keys)
        _plant_feet(run, g, model, ids)
        _attach_props(run, gi, g, ids, seed, keys)
    events.sort(key=lambda e: e[0])
    pos = np.concatenate(all_pos) if all_pos else np.zeros((0, 3))
    run.centre = pos.mean(axis=0) if len(pos) else np.zeros(3)
    extent = float(np.max(np.linalg.norm(pos - run.centre, axis=1))) if len(pos) else 1.0
    run.extent = max(extent, 1.0)
    return run


def camera_at(run: Run, t: float, aspect: float):
    """The scene camera at time ``t`` (fixed, orbit around the crowd, or following a character)."""
    from .camera import Camera

    cam = run.scene.data["camera"]
    target = np.asarray(cam["target"]) if cam["target"] is not None else run.centre + [0.0, 1.0, 0.0]
    if cam["mode"] == "fixed":
        return Camera(position=cam["position"], target=tuple(target), yfov_deg=cam["fov"])
    if cam["mode"] == "orbit":
        radius = cam["radius"] or (run.extent * 1.6 + 4.0)
        a = 2 * math.pi * t / cam["period"] if cam["period"] > 0 else 0.0
        eye = target + np.array([radius * math.sin(a), cam["height"], radius * math.cos(a)])
        return Camera(position=tuple(eye), target=tuple(target), yfov_deg=cam["fov"])
    group = run.groups[min(cam["group"], len(run.groups) - 1)]
    world = run.world
    alive = group.ids[world.alive(group.ids)]
    if not len(alive):
        return Camera(position=cam["position"], target=tuple(target), yfov_deg=cam["fov"])
    entity = alive[min(cam["member"], len(alive) - 1)]
    row = int(world.rows(entity)[0])
    m = world.joint_world_matrices(group.model)[row]
    root = m[0, :3, 3].astype(np.float64)
    place = world.table(group.model).columns["placement"][row]
    forward = place[:3, 2] / max(np.linalg.norm(place[:3, 2]), 1e-9)
    eye = root - forward * cam["distance"] + np.array([0.0, cam["height"], 0.0])
    return Camera(position=tuple(eye), target=tuple(root), yfov_deg=cam["fov"])


def frame_range(scene: Scene, frames=None) -> range:
    out = scene.output
    if frames is not None:
        return range(*frames)
    if out["frames"] is not None:
        return range(int(out["frames"][0]), int(out["frames"][1]))
    return range(int(round(out["duration"] * out["fps"])))


def parse_frames(text: str):
    """``"A:B"`` -> (A, B) for ``--frames``; ApiError on anything else."""
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise ApiError(f"--frames: expected FIRST:END (e.g. 0:90), got {text!r}") from None
    if not 0 <= a < b:
        raise ApiError(f"--frames: expected 0 <= FIRST < END, got {text!r}")
    return a, b


def parse_resolution(text: str):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ApiError(f"--resolution: expected WIDTHxHEIGHT (e.g. 640x360), got {text!r}") from None
    if w < 16 or h < 16:
        raise ApiError(f"--resolution: expected at least 16x16 pixels, got {text!r}")
    return w, h


def memory_estimate(scene: Scene, *, resolution: tuple[int, int] | None = None, frames: tuple[int, int] | None = None,
                    out: str | os.PathLike | None = None) -> list:
    """What a run of ``scene`` will allocate, before anything is: ``[(what, bytes)]``, largest first.

    Per model: its characters' table rows (every column of systems.columns, at the table's
    capacity: it grows by doubling), and the renderer's vertex, colour and index buffers (one
    slot per character, rounded up to a power of two); then the frame buffers, and a GIF's frames
    (kept in memory until it is encoded). Models already loaded are not counted.
    """
    from .limits import format_bytes, row_bytes
    from .render_gl import capacity

    data = scene.data
    o = data["output"]
    width, height = resolution or (int(o["resolution"][0]), int(o["resolution"][1]))
    rng = frame_range(scene, frames)
    counts, layers = {}, {}
    for g in data["crowd"]:
        loco = len(g["locomotion"]["clips"] or [])
        need = max(loco, 1) + len(g["layers"]) + len(g["actions"])
        counts[g["model"]] = counts.get(g["model"], 0) + g["count"]
        layers[g["model"]] = max(layers.get(g["model"], 2), need)
        for att in g["attachments"]:
            counts[att["model"]] = counts.get(att["model"], 0) + math.ceil(g["count"] * att["fraction"])
            layers.setdefault(att["model"], 2)
    parts = []
    for name, n in counts.items():
        model = scene.models.get(name)
        if model is None or n == 0:
            continue
        j, v, t = model.skeleton.num_joints, model.mesh.num_vertices, model.mesh.num_triangles
        cap = 16
        while cap < n:
            cap *= 2
        each = row_bytes(layers[name], j, v, sum(level.mesh.num_vertices for level in model.levels))
        parts.append((f"{n:,} characters of model {name!r} ({format_bytes(each)} each)", cap * each))
        slot = v * (3 + 3 + 4 + 4 + (2 if model.mesh.uvs is not None else 0)) * 4 + t * 3 * (8 + 4)
        parts.append((f"the renderer's buffers for model {name!r}", capacity(n) * slot))
    parts.append((f"{width}x{height} frame buffers", width * height * (4 + 4 + 3 + 3)))
    path = Path(out or o["path"])
    if path.suffix.lower() == ".gif":
        parts.append((f"{len(rng):,} GIF frames held until encoded", len(rng) * width * height * 3 * 2))
    return sorted(parts, key=lambda p: -p[1])


def check_resources(scene: Scene, *, resolution=None, frames=None, out=None, max_memory: int | None = None) -> int:
    """Refuse (:class:`~oslecs.errors.ResourceError`) a run that would not fit in memory
    (``max_memory`` bytes; default: what the machine has available); returns the estimate."""
    from .limits import MemoryBudget, format_bytes

    parts = memory_estimate(scene, resolution=resolution, frames=frames, out=out)
    total = sum(b for _, b in parts)
    shown = ", ".join(f"{what}: {format_bytes(b)}" for what, b in parts[:3])
    MemoryBudget(max_memory).check(total, f"{scene.path}: the run ({shown})")
    return total


def check_output(path: str | os.PathLike, *, estimate: int = 0) -> None:
    """Before any work: the output's folder exists and takes a new file (a probe is created and
    removed), and its free space holds ``estimate`` bytes."""
    import shutil

    from .errors import ResourceError
    from .video import partial_path

    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise ApiError(f"{path}: the folder {folder} does not exist" if not folder.exists()
                       else f"{path}: {folder} is not a folder")
    if path.is_dir() and path.suffix:
        raise ApiError(f"{path}: is a folder; a {path.suffix} output is one file")
    if path.exists() and not path.is_dir() and not path.suffix:
        raise ApiError(f"{path}: is a file; an output without an extension is a folder of PNG frames")
    probe = partial_path(path)  # (named as a writer's temporary: a killed run's is swept like one)
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise ApiError(f"{path}: cannot write in {folder}: {e.strerror or e}") from None
    free = shutil.disk_usage(folder).free
    if estimate > free:
        from .limits import format_bytes

        raise ResourceError(f"{path}: the output needs about {format_bytes(estimate)} and {folder} has "
                            f"{format_bytes(free)} free")


def output_size_estimate(path: str | os.PathLike, width: int, height: int, frames: int) -> int:
    """A generous estimate of an output's size in bytes (H.264 at crf 18: about 0.1 byte a pixel
    a frame; PNG at level 1: 1.5; GIF: 1), for the free-space check."""
    per_pixel = {".mp4": 0.1, ".m4v": 0.1, ".gif": 1.0}.get(Path(path).suffix.lower(), 1.5)
    return int(width * height * frames * per_pixel)


def run_scene(scene: Scene, *, out: str | os.PathLike | None = None, frames: tuple[int, int] | None = None,
              resolution: tuple[int, int] | None = None, quiet: bool = False, effect_kinds: dict | None = None,
              max_memory: int | None = None, characters: bool = True, progress=None) -> dict:
    """Render ``scene`` to its output (or ``out``); returns the timing summary (ms per frame).
    ``characters=False`` renders the scene without its characters (the same ground and camera).
    ``progress``: an object with ``update(n)``, told of each frame written (instead of the bar).

    Everything that can be known before the first frame is checked first (the output's type,
    size and frame range, that its folder takes a file and has room, that the run fits in
    ``max_memory`` bytes or the machine's available memory); nothing is written until then."""
    from .render import Renderer
    from .scene_schema import output_problems
    from .video import open_writer

    data = scene.data
    o = data["output"]
    width, height = resolution or (int(o["resolution"][0]), int(o["resolution"][1]))
    fps = float(o["fps"])
    dt = 1.0 / fps
    rng = frame_range(scene, frames)
    path = Path(out or o["path"])
    keys = ("--out" if out else "output.path", "--resolution" if resolution else "output.resolution",
            "--frames" if frames else "output.frames")
    found = output_problems(path, (width, height), fps, (rng.start, rng.stop), keys)
    if found:
        raise ApiError("; ".join(f"{key}: {message}" for key, message in found))
    check_resources(scene, resolution=(width, height), frames=frames, out=path, max_memory=max_memory)
    check_output(path, estimate=output_size_estimate(path, width, height, len(rng)))
    ground = data["ground"]
    detail = data["level_of_detail"]
    lights = _lights(data["lights"])
    with interrupts.deferred():  # a signal stops the run at the next frame (oslecs.interrupts)
        t_build = _time.perf_counter()
        run = build(scene, effect_kinds, max_memory=max_memory)
        build_ms = (_time.perf_counter() - t_build) * 1e3
        _log.info("%s: %d characters of %d models built in %.0f ms; frames %d to %d at %dx%d to %s", scene.path,
                  run.world.count(), len(run.world.models), build_ms, rng.start, rng.stop - 1, width, height, path)
        timings = {"animation": [], "rendering": [], "encoding": []}
        bar = None
        terrain = scene.ground is not None  # drawn as a prop (build); contact discs would lie flat at y = 0
        with Renderer(width, height, background=tuple(o["background"][:3]), ground=ground["enabled"] and not terrain,
                      ground_color=tuple(ground["color"][:3]), ground_size=ground["size"] or None,
                      shadows="none" if terrain else ground["shadows"], culling=detail["culling"]) as renderer:
            for model, (ids, rgb) in run.tints.items():
                renderer.set_tint(model, ids, rgb)
            with open_writer(path, fps=fps, size=(width, height)) as writer:
                if progress is not None:
                    bar = progress
                elif not quiet:
                    from tqdm.auto import tqdm  # a widget in notebooks, a text bar in a terminal

                    bar = tqdm(total=len(rng), unit="frame", file=sys.stderr, dynamic_ncols=True, leave=True)
                try:
                    _play(run, renderer, writer, rng, dt, width / height, lights, detail, timings, bar, characters)
                    interrupts.check()
                    writer.close()
                    interrupts.forget()  # a signal while the output was being finished: it is complete
                finally:
                    if bar is not None:
                        bar.close()
    summary = {k: float(np.median(v) * 1e3) if v else 0.0 for k, v in timings.items()}  # median: warm-up aside
    summary.update(frames=len(rng), build_ms=build_ms, output=str(path),
                   characters=run.world.count(), total_s=float(sum(map(sum, timings.values()))) + build_ms / 1e3)
    return summary


def _play(run: Run, renderer, writer, rng: range, dt: float, aspect: float, lights, detail: dict, timings: dict,
          bar, characters: bool = True) -> None:
    """Step the world through frames ``0 .. rng.stop - 1`` and render and write those in ``rng``,
    checking for a signal before each (``timings``: seconds per frame of each phase)."""
    reduce_rates, share_poses = max(detail["update_every"]) > 1, max(detail["share_step"]) > 0
    if share_poses:  # characters sharing a pose are drawn from one skinned mesh, instanced
        run.world.set_instanced_sharing(True)
    culling = None
    levels = detail["mesh_levels"] and any(model.levels for model in run.scene.models.values())
    if (detail["culling"] and renderer.culling) or levels or detail["impostor_below_px"]:
        from .culling import ViewDetail

        culling = ViewDetail(culling=detail["culling"] and renderer.culling,
                             pixel_error=detail["pixel_error"] if levels else None, height=renderer.height,
                             impostor_below_px=detail["impostor_below_px"] or None,
                             impostor_share=detail["impostor_share"])
    for f in range(rng.stop):
        interrupts.check()
        t0 = _time.perf_counter()
        now = f * dt
        run.fire_actions(now)
        if f:
            run.travel(dt)
        camera = camera_at(run, now, aspect)
        if reduce_rates or share_poses:
            eye = camera.position
            if reduce_rates:
                run.world.set_update_rate_by_distance(eye, detail["distances"], detail["update_every"])
            if share_poses:
                run.world.set_pose_sharing_by_distance(eye, detail["distances"], detail["share_step"])
        # from frame 0 even before the range: the levels' hysteresis makes them depend on the
        # frames before, and a run of frames A:B gives the frames of the whole run's A:B
        if culling is not None:
            culling.before(run.world, camera, aspect)
        run.world.step(dt if f else 0.0)
        if culling is not None:
            culling.after(run.world, camera, aspect)
        t1 = _time.perf_counter()
        if f < rng.start:
            continue
        frame = renderer.render(run.world, camera, lights, characters=characters)
        t2 = _time.perf_counter()
        writer.write(frame)
        t3 = _time.perf_counter()
        timings["animation"].append(t1 - t0)
        timings["rendering"].append(t2 - t1)
        timings["encoding"].append(t3 - t2)
        if bar is not None:
            bar.update(1)


def _lights(specs):
    from .camera import AmbientLight, DirectionalLight, PointLight

    if not specs:
        return None
    out = [AmbientLight()]
    for s in specs:
        if s["type"] == "directional":
            out.append(DirectionalLight(direction=tuple(s["direction"]), color=tuple(s["color"][:3]),
                                        intensity=s["intensity"]))
        else:
            out.append(PointLight(position=tuple(s["position"]), color=tuple(s["color"][:3]), intensity=s["intensity"]))
    return out

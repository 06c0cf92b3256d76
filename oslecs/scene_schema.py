"""Every key of a scene file, declared once: type, default, unit, meaning, example."""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass
from pathlib import Path

from systems.blending import BLEND_MODES as _BLEND
from systems.clock import MODES as _CLOCK

from .errors import ApiError, did_you_mean
from .impostors import IMPOSTOR_BELOW_PX, IMPOSTOR_SHARE
from .lod import PIXEL_ERROR
from .limits import MAX_FRAMES, MAX_LAYERS, MAX_SIDE
from .masks import JointMask
from .placement import Facing, Placement
from .props import PROCEDURAL_PROPS
from .random import Choice, Normal, Pick, Uniform
from .schema import Key, Problem, Table, boolean, custom, list_of, number, show, string, vector
from .video import WRITER_EXTENSIONS

PLACEMENTS = ("grid", "random", "disc", "line", "path", "list")
BLEND_MODES = tuple(_BLEND)  # the stages' own vocabularies: what the World accepts
LOOP_MODES = tuple(_CLOCK)
UP_AXES = ("+Y", "+Z", "-Y", "-Z", "+X", "-X")


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _distribution(value, path, problems, *, of="number"):
    """A number, or ``{uniform = [a, b]}``, ``{normal = [mean, std], clip = [lo, hi]}``, ``{choice = [...]}``,
    as what the runner draws from: a float, a :class:`~oslecs.random.Uniform`, a ``Normal``, a
    ``Choice`` (numbers) or a :class:`~oslecs.random.Pick` (other items); None after a problem."""
    expected = f"expected a {of} or a distribution ({{uniform = [a, b]}}, {{normal = [mean, std]}}, {{choice = [...]}})"
    if _is_number(value):
        return float(value)
    if not isinstance(value, dict):
        problems.append(Problem(path, f"{expected}, got {show(value)}"))
        return None
    kinds = [k for k in ("uniform", "normal", "choice") if k in value]
    allowed = {"uniform": {"uniform"}, "normal": {"normal", "clip"}, "choice": {"choice", "weights"}}
    if len(kinds) != 1:
        problems.append(Problem(path, f"{expected}, got {show(value)}"))
        return None
    kind = kinds[0]
    for key in value:
        if key not in allowed[kind]:
            problems.append(Problem(f"{path}.{key}", f"unknown key in a {kind} distribution"
                                                     f"{did_you_mean(key, sorted(allowed[kind]))}"))
    args = value[kind]
    if kind in ("uniform", "normal"):
        if not (isinstance(args, list) and len(args) == 2 and all(_is_number(a) for a in args)):
            problems.append(Problem(f"{path}.{kind}", f"expected two numbers, got {show(args)}"))
            return None
        before = len(problems)
        if kind == "uniform" and args[1] < args[0]:
            problems.append(Problem(f"{path}.uniform", f"expected [low, high] with low <= high, got {show(args)}"))
        if kind == "normal" and args[1] < 0:
            problems.append(Problem(f"{path}.normal", f"the standard deviation must not be negative, got {args[1]}"))
        clip = value.get("clip")
        if clip is not None and not (isinstance(clip, list) and len(clip) == 2 and all(_is_number(c) for c in clip)
                                     and clip[0] <= clip[1]):
            problems.append(Problem(f"{path}.clip", f"expected [low, high] numbers, got {show(clip)}"))
        if len(problems) > before:
            return None
        a, b = (float(x) for x in args)
        return Uniform(a, b) if kind == "uniform" else Normal(a, b, clip=tuple(clip) if clip else None)
    if not isinstance(args, list) or not args:
        problems.append(Problem(f"{path}.choice", f"expected a non-empty list, got {show(args)}"))
        return None
    weights = value.get("weights")
    if weights is not None and not (isinstance(weights, list) and len(weights) == len(args)
                                    and all(_is_number(w) and w >= 0 for w in weights) and sum(weights) > 0):
        problems.append(Problem(f"{path}.weights", f"expected {len(args)} non-negative numbers, got {show(weights)}"))
        return None
    try:
        return Choice(args, weights=weights) if all(_is_number(a) for a in args) else Pick(args, weights)
    except (ApiError, TypeError) as e:  # items of a kind no choice takes (a table, say)
        problems.append(Problem(f"{path}.choice", f"expected a list of values, got {show(args)} ({e})"))
        return None


def dist(default=None, *, doc="", unit="", example="", low=None, high=None):
    def check(value, path, problems):
        out = _distribution(value, path, problems)
        if isinstance(out, Pick):
            problems.append(Problem(f"{path}.choice", f"expected numbers, got {show(list(out.items))}"))
            return None
        if isinstance(out, float) and ((low is not None and out < low) or (high is not None and out > high)):
            problems.append(Problem(path, f"expected a number between {low} and {high}, got {show(value)}"))
        return out

    return custom("number or distribution", check, default, doc=doc, unit=unit, example=example)


def _color(value, path, problems):
    if isinstance(value, list) and len(value) in (3, 4) and all(_is_number(c) and 0 <= c <= 1 for c in value):
        return [float(c) for c in value]
    problems.append(Problem(path, f"expected a colour [r, g, b] with components in 0..1, got {show(value)}"))
    return None


def color(default=None, *, doc="", example="[0.8, 0.2, 0.2]"):
    return custom("colour [r, g, b] (0..1)", _color, default, doc=doc, example=example)


def _morph_weights(value, path, problems):
    """``{target name = number or distribution}`` (names checked against the model later)."""
    if not isinstance(value, dict):
        problems.append(Problem(path, f"expected a table of morph target name = weight, got {show(value)}"))
        return None
    out = {}
    for name, weight in value.items():
        where = f"{path}.{name}"
        got = _distribution(weight, where, problems)
        if isinstance(got, Pick):
            problems.append(Problem(f"{where}.choice", f"expected numbers, got {show(list(got.items))}"))
            continue
        if isinstance(got, float) and not -1e3 <= got <= 1e3:
            problems.append(Problem(where, f"expected a weight between -1000 and 1000, got {show(weight)}"))
            continue
        if got is not None:
            out[name] = got
    return out


def color_choice(default=None, *, doc="", example="{choice = [[1, 0, 0], [0, 0, 1]]}"):
    def check(value, path, problems):
        if isinstance(value, dict):
            out = _distribution(value, path, problems, of="colour")
            if out is None:
                return None
            if not isinstance(out, (Pick, Choice)):
                problems.append(Problem(path, "a colour distribution must be {choice = [[r, g, b], ...]}"))
                return None
            items = out.items if isinstance(out, Pick) else value["choice"]
            colours = [_color(c, f"{path}.choice[{i}]", problems) for i, c in enumerate(items)]
            return Pick(colours, out.weights) if None not in colours else None
        return _color(value, path, problems)

    return custom("colour or {choice = [colours]}", check, default, doc=doc, example=example)


def clip_choice(default=None, *, doc="", example='"walk" or {choice = ["walk", "idle"], weights = [3, 1]}'):
    def check(value, path, problems):
        if isinstance(value, str):
            return value
        out = _distribution(value, path, problems, of="clip name")
        if out is None:
            return None
        if not isinstance(out, Pick) or not all(isinstance(a, str) for a in out.items):
            problems.append(Problem(path, f"expected a clip name or {{choice = [names]}}, got {show(value)}"))
            return None
        return out

    return custom("clip name or {choice = [names], weights = [...]}", check, default, doc=doc, example=example)


@dataclass(frozen=True)
class MaskSpec:
    """A layer's or an action's joint mask as the scene gives it: the clip's animated joints
    (``kind = "clip"``), a subtree (``joints``: its root) or listed joints."""

    kind: str
    joints: tuple = ()
    weight: float = 1.0
    include_root: bool = True

    def build(self, model, clip: str) -> JointMask:
        """The mask on ``model``'s skeleton (``clip``: the clip a ``"clip"`` mask follows)."""
        sk = model.skeleton
        if self.kind == "clip":
            return JointMask.from_clip(sk, model.clips[clip])
        if self.kind == "subtree":
            return JointMask.subtree(sk, self.joints[0], weight=self.weight, include_root=self.include_root)
        return JointMask.joints(sk, list(self.joints), weight=self.weight)


def _mask(value, path, problems):
    if value == "clip":
        return MaskSpec("clip")
    if isinstance(value, dict):
        keys = set(value)
        if keys <= {"subtree", "weight", "include_root"} and isinstance(value.get("subtree"), str):
            return MaskSpec("subtree", (value["subtree"],), float(value.get("weight", 1.0)),
                            bool(value.get("include_root", True)))
        if keys <= {"joints", "weight"} and isinstance(value.get("joints"), list) \
                and all(isinstance(j, str) for j in value["joints"]):
            return MaskSpec("joints", tuple(value["joints"]), float(value.get("weight", 1.0)))
    problems.append(Problem(path, 'expected "clip", {subtree = "JointName"} or {joints = ["A", "B"]}, got '
                                  f"{show(value)}"))
    return None


MASK = custom('"clip", {subtree = NAME} or {joints = [NAMES]}', _mask, None,
              doc="joints the layer drives: the joints its clip moves, a joint and all below it, or a list",
              example='{subtree = "RightShoulder"}')


def _placement_extra(out, path, problems):
    need = {"grid": ["spacing"], "random": ["size"], "disc": ["radius"], "line": ["start", "end"],
            "path": ["points"], "list": ["positions"]}.get(out.get("kind"), [])
    for key in need:
        if out.get(key) is None:
            problems.append(Problem(f"{path}.{key}", f'required for placement kind "{out.get("kind")}"'))


PLACEMENT = Table({
    "kind": string("grid", doc="how characters are laid out", choices=PLACEMENTS),
    "origin": vector(3, [0.0, 0.0, 0.0], doc="centre of the layout (grid, random, disc)", unit="m"),
    "spacing": number(1.5, doc="distance between neighbours (grid)", unit="m", low=0),
    "columns": number(None, integer=True, low=1, doc="grid columns (default: about a square)"),
    "size": vector(2, None, doc="width (x) and depth (z) of the rectangle (random)", unit="m"),
    "radius": number(None, doc="radius of the disc (disc)", unit="m", low=0),
    "min_spacing": number(0.0, doc="minimum distance between characters (random, disc)", unit="m", low=0),
    "start": vector(3, None, doc="first point of the line (line)", unit="m"),
    "end": vector(3, None, doc="last point of the line (line)", unit="m"),
    "points": list_of(vector(3), default=None, doc="polyline the characters are spread along (path)",
                      example="[[0, 0, 0], [5, 0, 5]]"),
    "positions": list_of(vector(3), default=None, doc="one position per character (list)"),
}, doc="Where the group's characters stand. Positions are on the ground (y = 0 unless given).",
    extra=_placement_extra, into=Placement)


def _facing(value, path, problems):
    if _is_number(value):
        return Facing("fixed", angle=float(value))
    if value in ("random", "along"):
        return Facing(value)
    if isinstance(value, dict) and set(value) == {"toward"} and isinstance(value["toward"], list) \
            and len(value["toward"]) == 3 and all(_is_number(v) for v in value["toward"]):
        return Facing("toward", point=[float(v) for v in value["toward"]])
    problems.append(Problem(path, 'expected an angle in degrees, "random", "along" or {toward = [x, y, z]}, got '
                                  f"{show(value)}"))
    return None


LAYER = Table({
    "clip": string(None, doc="clip of this layer", required=True),
    "weight": dist(1.0, doc="blend weight", low=0),
    "blend": string("blend", doc="blend mode (see systems.blending)", choices=BLEND_MODES),
    "mask": MASK,
    "sync": number(None, integer=True, low=0, high=7, doc="phase-sync group shared with other layers"),
    "time": dist(0.0, doc="start time on the clip", unit="s", example="{uniform = [0, 1]}"),
    "speed": dist(1.0, doc="playback rate (negative: backwards)"),
    "mode": string("loop", doc="clock mode", choices=LOOP_MODES),
}, doc="Extra animation layers above layer 0, in order.", array=True)

ACTION = Table({
    "clip": string(None, doc="clip to play once", required=True),
    "fraction": number(1.0, doc="share of the group that plays it (chosen with the group seed)", low=0, high=1),
    "at": dist(0.0, doc="start time of each character's action", unit="s", example="{uniform = [1, 8]}"),
    "mask": MASK,
    "blend": string("override", doc="blend mode", choices=BLEND_MODES),
    "weight": number(1.0, doc="weight at full strength", low=0),
    "speed": number(1.0, doc="playback rate"),
    "fade_in": number(0.2, doc="fade-in time", unit="s", low=0),
    "fade_out": number(0.2, doc="fade-out time before the clip ends", unit="s", low=0),
}, doc="Triggered one-shot actions (a wave), on a free layer, fading in and out.", array=True)


def _effect_param(value, path, problems):
    if isinstance(value, list):
        if all(_is_number(v) for v in value):
            return [float(v) for v in value]
        problems.append(Problem(path, f"expected numbers, got {show(value)}"))
        return None
    out = _distribution(value, path, problems)
    if isinstance(out, Pick):
        problems.append(Problem(f"{path}.choice", f"expected numbers, got {show(list(out.items))}"))
        return None
    return out


EFFECT = Table({
    "kind": string(None, doc="effect name: a built-in (lean, sway, limp, look_at, jitter, proportions) or "
                             "one registered by the program", required=True),
    "joints": list_of(string(), default=None, doc="joints it acts on (default: the effect's own choice)"),
    "subtree": string(None, doc="instead of joints: this joint and everything below it"),
    "seed": number(None, integer=True, doc="seed of its parameter draws (default: derived from the group seed)"),
}, doc="Function-controlled effects. Every other key is a parameter or option of the effect kind: a "
       "number, a list (vectors), or a distribution drawn per character.", array=True,
    open_keys=custom("parameter", _effect_param))

def _locomotion_extra(out, path, problems):
    if out.get("clips") and out.get("points") is not None and len(out["clips"]) != len(out["points"]):
        problems.append(Problem(f"{path}.points", f"expected one point per clip ({len(out['clips'])}), "
                                                  f"got {len(out['points'])}"))
    pts = out.get("points") or []
    if any(b <= a for a, b in zip(pts, pts[1:])):
        problems.append(Problem(f"{path}.points", f"expected increasing numbers, got {show(pts)}"))


LOCOMOTION = Table({
    "clips": list_of(string(), default=None, doc="cycles blended by the parameter, in order (layers 0..K-1)",
                     example='["Walk", "Run"]'),
    "points": list_of(number(), default=None, doc="parameter value at which each clip has full weight",
                      unit="m/s", example="[0.6, 2.4]"),
    "value": dist(1.0, doc="each character's parameter (its speed)", unit="m/s", example="{uniform = [0.6, 2.4]}"),
}, doc="Phase-synchronised locomotion: the clips play in one sync group, weighted by a 1-D blend of the "
       "parameter (oslecs.blend1d), so feet stay in step and the cycle length follows the weights. "
       "Replaces `clip` when given.", extra=_locomotion_extra)

ATTACHMENT = Table({
    "model": string(None, doc="the prop: name of a [models.NAME] table (a procedural prop, a mesh file, or any "
                              "model, animated or not)", required=True, example='"lantern"'),
    "joint": string(None, doc="joint of the group's model that carries it", required=True, example='"RightHand"'),
    "offset": vector(3, [0.0, 0.0, 0.0], doc="position of the prop's origin in the joint's frame", unit="m",
                     example="[0, -0.05, 0.02]"),
    "rotation": vector(3, [0.0, 0.0, 0.0], doc="turn of the prop in the joint's frame: about x, then y, then z",
                       unit="degrees", example="[0, 0, 90]"),
    "scale": number(1.0, doc="extra uniform scale of the prop (on top of its model's scale)", positive=True),
    "fraction": number(1.0, doc="share of the group that carries one (chosen with the seed)", low=0, high=1),
    "seed": number(None, integer=True, doc="seed of the choice of carriers and of the prop's draws (default: "
                                           "derived from the group seed)"),
    "clip": string(None, doc="clip the prop plays (a prop can be an animated model)"),
    "time": dist(0.0, doc="start time on the prop's clip", unit="s"),
    "speed": dist(1.0, doc="playback rate of the prop's clip"),
    "tint": color(None, doc="colour multiplier of the props (default: their model's tint)"),
}, doc="Props carried rigidly by the group's characters: one prop per chosen character, following its joint "
       "every frame after the character's effects (oslecs.World.attach). The prop keeps its model's `scale` "
       "and `up`, and the offset is in metres whatever the carrier's scale: with no offset or rotation the "
       "prop's origin is at the joint and its up axis along the joint's y axis.", array=True)

GOAL_KINDS = ("none", "point", "offset", "waypoints", "path", "wander", "exits")


def ground_point(default=None, **docs) -> Key:
    """A point on the ground, ``[x, z]``, also accepted as ``[x, y, z]`` (y left out): validated
    to ``[x, z]``."""
    key = vector(2, default, sizes=(2, 3), **docs)
    check = key.check

    def flat(v, path, problems):
        out = check(v, path, problems)
        return [out[0], out[-1]] if isinstance(out, list) else out

    return dataclasses.replace(key, check=flat)


_GROUND_POINT = ground_point()


def _goal_extra(out, path, problems):
    kind = out.get("kind")
    need = {"point": ["at"], "offset": ["by"], "waypoints": ["points"], "path": ["points"], "wander": ["area"],
            "exits": ["exits"]}.get(kind, [])
    for key in need:
        if out.get(key) is None:
            problems.append(Problem(f"{path}.{key}", f'required for goal kind "{kind}"'))
    pts = out.get("points")
    if kind == "path" and pts is not None and len(pts) < 2:
        problems.append(Problem(f"{path}.points", f"a path needs at least two points, got {len(pts)}"))
    if kind == "waypoints" and pts is not None and len(pts) < 1:
        problems.append(Problem(f"{path}.points", "expected at least one waypoint"))
    area = out.get("area")
    if kind == "wander" and area is not None and (area[2] <= area[0] or area[3] <= area[1]):
        problems.append(Problem(f"{path}.area", "expected [x0, z0, x1, z1] with x0 < x1 and z0 < z1, "
                                                f"got {show(area)}"))
    then, exits = out.get("then"), out.get("exits")
    if then is not None and exits is not None and len(then) != len(exits):
        problems.append(Problem(f"{path}.then", f"expected one point per exit ({len(exits)}), got {len(then)}"))


GOAL = Table({
    "kind": string("none", doc="where the agents go: nowhere (they stand and make way), a point, a point of their "
                               "own (offset from where each starts), waypoints in order, along a path, wandering "
                               "in an area, or to the nearest of several exits",
                   choices=GOAL_KINDS),
    "at": ground_point(doc="the point (point); ground points are [x, z] (or [x, y, z], y unused)",
                 unit="m", example="[12, 0]"),
    "by": ground_point(doc="each agent's goal is its start moved by this (offset)", unit="m",
                 example="[18, 0]"),
    "points": list_of(_GROUND_POINT, default=None, doc="waypoints (waypoints) or the polyline followed (path, at "
                                                       "least two)", unit="m", example="[[0, 0], [10, 5], [20, 0]]"),
    "loop": boolean(False, doc="start the waypoints again after the last (waypoints)"),
    "width": number(0.0, doc="width of the path's lane: each agent keeps a seeded offset across it (path)",
                    unit="m", low=0),
    "lookahead": number(1.5, doc="distance ahead on the path the agents aim at (path)", unit="m", positive=True),
    "area": vector(4, None, doc="[x0, z0, x1, z1] box the agents wander in (wander)", unit="m"),
    "exits": list_of(_GROUND_POINT, default=None, doc="exit points; each agent heads for the nearest (exits)",
                     unit="m", example="[[0, -10], [15, 0]]"),
    "then": list_of(_GROUND_POINT, default=None, doc="where the agents go after passing each exit, one per exit "
                                                     "(exits; default: they stop at the exit)", unit="m"),
    "reach": number(None, doc="distance at which a point counts as reached (default: 0.5 for a point, 0.8 "
                              "waypoints and paths, 0.6 wander and exits)", unit="m", positive=True),
    "seed": number(None, integer=True, doc="seed of the lanes and wander targets (default: from the group seed)"),
}, doc="The agents' goal.", extra=_goal_extra)

GAIT = Table({
    "idle": string(None, doc="clip played standing (default: a clip named like idle, stand or breath; \"\" for "
                             "none)"),
    "cycles": list_of(string(), default=None, doc="moving cycles, any order (default: clips named like walk and "
                                                  "run)", example='["walk", "run"]'),
    "speeds": list_of(number(positive=True), default=None, doc="each cycle's ground speed at playback rate 1 "
                                                               "(default: measured from its feet)", unit="m/s"),
}, doc="The locomotion an agent's character plays: the cycles blend by the agent's speed (phase-synced), played "
       "at the rate that makes the feet's ground speed the agent's; clips with root motion are made in place "
       "(the agent moves the character).")


def _agents_extra(out, path, problems):
    gait = out.get("gait") or {}
    if gait.get("speeds") is not None and gait.get("cycles") is None:
        problems.append(Problem(f"{path}.gait.speeds", "give the cycles too (gait.cycles), in the same order"))
    elif gait.get("speeds") is not None and len(gait["speeds"]) != len(gait["cycles"]):
        problems.append(Problem(f"{path}.gait.speeds", f"expected one speed per cycle ({len(gait['cycles'])}), "
                                                       f"got {len(gait['speeds'])}"))


AGENTS = Table({
    "radius": dist(0.3, doc="radius of each agent (kept apart by twice it)", unit="m", low=0.01, high=100),
    "speed": dist(1.3, doc="preferred walking speed", unit="m/s", low=0.01, high=100,
                  example="{normal = [1.3, 0.15], clip = [0.9, 1.7]}"),
    "max_speed": dist(None, doc="fastest the agent goes to make way (default: 1.5 x its speed, at least +0.5)",
                      unit="m/s", low=0.01, high=150),
    "max_accel": number(3.0, doc="how fast the agent changes velocity toward where it wants to go", unit="m/s^2",
                        positive=True),
    "turn_rate": number(270.0, doc="how fast the character turns to face its velocity", unit="degrees/s",
                        positive=True),
    "goal": GOAL,
    "gait": GAIT,
}, doc="Makes the group's characters agents: each walks toward its goal, avoiding the other agents (of every "
       "group) and the obstacles (ORCA), and its character's placement and locomotion follow it. The agents start "
       "at the placement, facing the `facing` direction.", default=None, extra=_agents_extra)


def _grid(value, path, problems):
    """A 2-D grid of numbers, rows of equal length, at least 2 x 2."""
    if not (isinstance(value, list) and len(value) >= 2 and all(isinstance(r, list) for r in value)):
        problems.append(Problem(path, f"expected at least two rows of heights ([[h, h, ...], [h, h, ...]]), "
                                      f"got {show(value)}"))
        return None
    width = len(value[0])
    for i, row in enumerate(value):
        if len(row) != width or width < 2:
            problems.append(Problem(f"{path}[{i}]", f"expected {max(width, 2)} heights like row 0 (at least 2), "
                                                    f"got {len(row)}"))
            return None
        for k, h in enumerate(row):
            if not _is_number(h):
                problems.append(Problem(f"{path}[{i}][{k}]", f"expected a height in metres, got {show(h)}"))
                return None
    return [[float(h) for h in row] for row in value]


def _ground_extra(out, path, problems):
    if out.get("heights") is not None and out.get("heights_file") is not None:
        problems.append(Problem(f"{path}.heights_file", "give heights or heights_file, not both"))


GROUND = Table({
    "enabled": boolean(True, doc="draw the ground: a plane at y = 0, or the height field's surface"),
    "color": color([0.55, 0.57, 0.55], doc="ground colour"),
    "size": number(0.0, doc="side of the square ground plane (0: fits the crowd; a height field is drawn over "
                            "its grid)", unit="m", low=0),
    "shadows": string("contact", doc="contact darkening under characters, or none (none over a height field)",
                      choices=("contact", "none")),
    "heights": custom("grid of numbers", _grid, None, doc="a height field: heights in metres, rows along +z, "
                      "columns along +x, `spacing` apart (bilinear between, the edges extend flat). Agents stand "
                      "on it and the feet of every group follow it", unit="m",
                      example="[[0, 0, 0], [0, 0.3, 0.1], [0, 0.2, 0.4]]"),
    "heights_file": string(None, doc="the height field from a file instead: a 2-D .npy array, or a .csv / "
                                     ".txt grid of numbers (rows along +z), relative to the scene file"),
    "origin": ground_point(None, doc="[x, z] of the field's first sample (default: the grid centred on the "
                                     "origin)", unit="m"),
    "spacing": number(1.0, doc="distance between neighbouring height samples", unit="m", positive=True),
}, doc="The ground: a plane at y = 0, or a height field.", extra=_ground_extra)

def _plant_choice(value, path, problems):
    if isinstance(value, bool) or value == "auto":
        return value
    problems.append(Problem(path, f'expected true, false or "auto", got {show(value)}'))
    return "auto"


FEET = Table({
    "plant": custom('true, false or "auto"', _plant_choice, "auto",
                    doc='plant the feet: locked where they touch down (no sliding), on the ground\'s height field, '
                        'by two-bone IK on the legs (oslecs.World.plant_feet). "auto": for agents with a gait, '
                        'and for every group of a humanoid model over a height field'),
    "lock": boolean(True, doc="hold a planted foot where it touched down until it lifts"),
    "tilt": number(1.0, doc="how far a planted foot turns from level towards the ground's slope", low=0, high=1),
    "pelvis": boolean(True, doc="lower the hips so that the lower foot reaches the ground"),
    "legs": list_of(list_of(string()), default=None, doc="joint names per leg, [upper, lower, foot] or with the "
                    "toe (default: the humanoid legs found in the skeleton)",
                    example='[["LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"], ...]'),
}, doc="Feet that grip the ground.")


def _crowd_extra(out, path, problems):
    place, count = out.get("placement"), out.get("count")
    capacity = place.capacity() if isinstance(place, Placement) else None
    if capacity is not None and isinstance(count, int) and capacity < count:
        problems.append(Problem(f"{path}.placement.positions", f"{capacity} position{'s' * (capacity != 1)} listed "
                                                               f"for {count} characters (count); give one each"))
    loco = out.get("locomotion") or {}
    layers = max(len(loco.get("clips") or []), 1) + len(out.get("layers") or []) + len(out.get("actions") or [])
    if layers > MAX_LAYERS:
        problems.append(Problem(f"{path}.layers", f"{layers} animation layers (locomotion clips, layers and actions); "
                                                  f"at most {MAX_LAYERS}"))


CROWD = Table({
    "model": string(None, doc="name of a [models.NAME] table", required=True),
    "count": number(1, integer=True, low=0, doc="number of characters"),
    "seed": number(None, integer=True, doc="seed of the group's random choices (default: from the scene seed)"),
    "placement": PLACEMENT,
    "facing": custom('angle, "random", "along" or {toward = [x, y, z]}', _facing, Facing("fixed", angle=0.0),
                     doc="heading about the up axis; 0 faces +z", unit="degrees", example='"random"'),
    "clip": clip_choice(None, doc="clip of layer 0 (none: the rest pose)"),
    "time": dist(0.0, doc="start time on the clip (per character)", unit="s", example="{uniform = [0, 1]}"),
    "speed": dist(1.0, doc="playback rate (per character)", example="{normal = [1, 0.1], clip = [0.7, 1.3]}"),
    "mode": string("loop", doc="clock mode of layer 0", choices=LOOP_MODES),
    "locomotion": LOCOMOTION,
    "travel": dist(0.0, doc="forward speed along the facing at playback speed 1 (scaled by each character's "
                            "speed); in-place cycles then walk over the ground", unit="m/s", example="1.13"),
    "tint": color_choice(None, doc="colour multiplier per character (default: the model's tint)"),
    "tint_jitter": number(0.0, doc="random brightness variation per character", low=0, high=1),
    "morph": custom("table of morph target name = weight or distribution", _morph_weights, {},
                    doc="morph target weights per character, fixed whatever the clips say (faces or body shapes "
                        "varied across a crowd; `oslecs info MODEL` lists the targets)",
                    example='{Smile = {uniform = [0, 1]}, Blink = 0}'),
    "layers": LAYER,
    "actions": ACTION,
    "effects": EFFECT,
    "attachments": ATTACHMENT,
    "agents": AGENTS,
    "feet": FEET,
}, doc="A group of characters of one model.", array=True, required=True, extra=_crowd_extra)

def _joint_pairs(value, path, problems):
    """``{target joint = "source joint"}``; an empty string leaves the target joint unmapped."""
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        problems.append(Problem(path, f'expected a table of target joint = "source joint" names, got {show(value)}'))
        return {}
    return {str(k): (v or None) for k, v in value.items()}


RETARGET = Table({
    "source": string(None, doc="motion file whose clip(s) this model plays (paths as for `path`)", required=True,
                     example='"bvh/cmu_reallusion_cc/005_02.bvh"'),
    "clip": string(None, doc="the source clip (default: every clip of the source)"),
    "name": string(None, doc="name of the new clip (default: the source clip's name)"),
    "map": custom("table of target = source joint names", _joint_pairs, {},
                  doc='overrides of the automatic joint map; "" leaves a joint unmapped',
                  example='{"leg_joint_L_1" = "CC_Base_L_Thigh"}'),
    "spread": boolean(False, doc="spread rotations along unmapped target chains"),
    "plant_feet": boolean(True, doc="lock the feet while the source's are planted (two-bone IK)"),
    "strict": boolean(False, doc="an implausible result (buried, folded, feet off the ground, limbs astray) is an "
                                 "error instead of a warning"),
}, doc="Skeleton fitting: clips of another skeleton retargeted onto this model (oslecs.retarget), so they "
       "can be used by name like its own. A result that looks implausible is reported as a warning naming the "
       "joints (`strict`: an error).", array=True)


MODEL = Table({
    "path": string(None, doc='model file (.glb .gltf .md5mesh .md5anim .bvh), "procedural:humanoid", a procedural '
                             f'prop ({", ".join(f"`procedural:{n}`" for n in PROCEDURAL_PROPS)}), or any other '
                             'mesh file trimesh reads (.obj .stl .ply .off ...) as a static prop',
                   required=True, example='"gltf/khronos/Fox.glb"'),
    "scale": number(1.0, doc="uniform scale from file units to metres", positive=True, example="0.01"),
    "up": string("+Y", doc="the file's up axis (turned to +Y)", choices=UP_AXES),
    "tint": color(None, doc="colour multiplier for every character of the model"),
    "texture": string(None, doc="image file replacing the model's base-colour textures"),
    "skinning": string("linear", doc="linear blend skinning, or dual quaternions: twisted joints keep their volume "
                                     "(no candy wrapper), at a higher cost (`oslecs bench --skinning`)",
                       choices=("linear", "dual_quaternion")),
    "retarget": RETARGET,
}, doc="Models by name, used by crowd groups.")

CAMERA = Table({
    "mode": string("fixed", doc="fixed, orbiting the crowd, or following one character",
                   choices=("fixed", "orbit", "follow")),
    "position": vector(3, [0.0, 4.0, 12.0], doc="eye position (fixed)", unit="m"),
    "target": vector(3, None, doc="point looked at (default: the crowd's centre)", unit="m"),
    "fov": number(45.0, doc="vertical field of view", unit="degrees", low=1, high=170),
    "radius": number(None, doc="orbit radius (default: fits the crowd)", unit="m", low=0),
    "height": number(4.0, doc="eye height above the target (orbit, follow)", unit="m"),
    "period": number(20.0, doc="time for one orbit", unit="s", low=0),
    "group": number(0, integer=True, low=0, doc="crowd group of the followed character (follow)"),
    "member": number(0, integer=True, low=0, doc="index of the followed character in its group (follow)"),
    "distance": number(6.0, doc="distance behind the followed character", unit="m", low=0),
}, doc="The camera.")

LIGHT = Table({
    "type": string("directional", doc="light type", choices=("directional", "point")),
    "direction": vector(3, [-0.4, -1.0, -0.6], doc="direction the light travels (directional)"),
    "position": vector(3, [0.0, 6.0, 0.0], doc="position (point)", unit="m"),
    "color": color([1.0, 1.0, 1.0], doc="light colour"),
    "intensity": number(3.0, doc="intensity (pyrender units)", low=0),
}, doc="Lights; without any, a key light and a fill light are used.", array=True)


def _obstacle_extra(out, path, problems):
    need = {"rectangle": ["center", "size"], "polygon": ["points"], "circle": ["center", "radius"],
            "wall": ["points"]}.get(out.get("kind"), [])
    for key in need:
        if out.get(key) is None:
            problems.append(Problem(f"{path}.{key}", f'required for obstacle kind "{out.get("kind")}"'))
    least = {"polygon": 3, "wall": 2}.get(out.get("kind"), 0)
    if out.get("points") is not None and len(out["points"]) < least:
        problems.append(Problem(f"{path}.points", f"a {out['kind']} needs at least {least} points, "
                                                  f"got {len(out['points'])}"))
    size = out.get("size")
    if size is not None and min(size) <= 0:
        problems.append(Problem(f"{path}.size", f"expected a positive width and depth, got {show(size)}"))


OBSTACLE = Table({
    "kind": string(None, doc="shape on the ground", choices=("rectangle", "polygon", "circle", "wall"),
                   required=True),
    "center": ground_point(doc="centre [x, z] (rectangle, circle)", unit="m"),
    "size": vector(2, None, doc="width along x and depth along z (rectangle)", unit="m"),
    "angle": number(0.0, doc="turn about +y (rectangle)", unit="degrees"),
    "radius": number(None, doc="radius (circle)", unit="m", positive=True),
    "points": list_of(_GROUND_POINT, default=None, doc="corners [x, z] in order (polygon, at least three), or the "
                                                       "line a wall runs along (wall, at least two)", unit="m",
                      example="[[0, 0], [4, 0], [2, 3]]"),
    "thickness": number(0.2, doc="thickness of a wall (wall)", unit="m", low=0),
    "height": number(1.0, doc="height it is drawn with (0: not drawn; agents avoid it either way)", unit="m", low=0),
    "color": color([0.62, 0.6, 0.56], doc="colour it is drawn with"),
}, doc="Static obstacles agents walk around (walls, pillars, benches).", array=True, extra=_obstacle_extra)

AVOIDANCE = Table({
    "neighbour_distance": number(3.0, doc="agents further apart than this ignore each other", unit="m",
                                 positive=True),
    "max_neighbours": number(10, integer=True, low=1, high=64, doc="nearest agents each agent takes into account"),
    "horizon": number(2.0, doc="how far ahead agents avoid each other", unit="s", positive=True),
    "obstacle_horizon": number(1.0, doc="how far ahead agents avoid obstacles", unit="s", positive=True),
    "area": vector(4, None, doc="[x0, z0, x1, z1]: the walkable area, walled in (default: unbounded); agents and "
                                "goals must be inside it", unit="m"),
}, doc="Local avoidance between agents (ORCA, as RVO2) and the walkable area.")


def output_problems(path: str, resolution, fps, frames, keys=("output.path", "output.resolution", "output.frames")):
    """What is wrong with an output of ``resolution`` (w, h) pixels and ``frames`` (first, end) at
    ``fps`` to ``path``: ``[(key, message)]``; ``keys`` name the scene keys (or CLI options) reported."""
    out = []
    ext = Path(str(path)).suffix.lower()
    if ext not in WRITER_EXTENSIONS:
        out.append((keys[0], f"unknown output type {ext!r}; expected .mp4, .gif or a folder name (PNG frames)"))
    w, h = resolution
    if w != int(w) or h != int(h) or not 16 <= w <= MAX_SIDE or not 16 <= h <= MAX_SIDE:
        out.append((keys[1], f"expected whole numbers of pixels from 16 to {MAX_SIDE}, got {show([w, h])}"))
    elif ext in (".mp4", ".m4v") and (w % 2 or h % 2):
        out.append((keys[1], f"H.264 video (.mp4) needs an even width and height, got {int(w)}x{int(h)}; use "
                             f"{int(w) + int(w) % 2}x{int(h) + int(h) % 2}, or write .gif or PNG frames"))
    a, b = frames
    if a != int(a) or b != int(b) or not 0 <= a < b:
        out.append((keys[2], f"expected [first, end) with 0 <= first < end, got {show([a, b])}"))
    elif b > MAX_FRAMES:
        out.append((keys[2], f"{int(b)} frames; at most {MAX_FRAMES:,} (a longer run: render it in parts with "
                             "--frames A:B)"))
    return out


def _output_extra(out, path, problems):
    if out.get("resolution") is None or out.get("fps") is None or out.get("duration") is None:
        return
    count = out["duration"] * out["fps"]
    if out.get("frames") is None and not count < MAX_FRAMES + 1:  # (1e308 s is inf frames)
        problems.append(Problem("output.duration", f"{show(out['duration'])} s at {out['fps']:g} fps is more than "
                                                   f"{MAX_FRAMES:,} frames, the most a run renders (render a longer "
                                                   "one in parts with --frames A:B)"))
        return
    frames = out["frames"] if out.get("frames") is not None else (0, round(count))
    if out.get("frames") is None and frames[1] < 1:
        problems.append(Problem("output.duration", f"expected at least one frame ({1 / out['fps']:.3g} s at "
                                                   f"{out['fps']:g} fps), got {show(out['duration'])} s"))
        frames = (0, 1)
    keys = ("output.path", "output.resolution", "output.frames" if out.get("frames") is not None else "output.duration")
    for key, message in output_problems(out.get("path") or "", out["resolution"], out["fps"], frames, keys):
        problems.append(Problem(key, message))


OUTPUT = Table({
    "path": string("out.mp4", doc="output file: .mp4 (H.264), .gif, or a folder name without extension (PNG frames)"),
    "resolution": vector(2, [640.0, 360.0], doc="width and height in pixels", example="[1280, 720]"),
    "fps": number(30.0, doc="frames per second", low=1, high=240),
    "duration": number(5.0, doc="length of the run", unit="s", low=0),
    "frames": vector(2, None, doc="frame range [first, end) instead of duration"),
    "background": color([0.78, 0.84, 0.9], doc="background colour"),
}, doc="What is rendered and where it goes.", extra=_output_extra)

def _detail_extra(out, path, problems):
    d = out.get("distances") or []
    if any(b <= a for a, b in zip(d, d[1:])):
        problems.append(Problem(f"{path}.distances", f"expected distances in ascending order, got {show(d)}"))
    for key, what, empty in (("update_every", "rates", [1]), ("share_step", "steps", [0.0])):
        values = out.get(key) or empty
        if len(values) == 1:  # one value: every band
            values = values * (len(d) + 1)
        elif len(values) != len(d) + 1:
            problems.append(Problem(f"{path}.{key}", f"expected {len(d) + 1} {what} (one more than distances, "
                                                     f"nearest band first) or one for every band, got {show(values)}"))
        out[key] = values


LEVEL_OF_DETAIL = Table({
    "distances": list_of(number(low=0), default=[], doc="limits of the distance bands from the camera, ascending",
                         unit="m", example="[15, 40]"),
    "update_every": list_of(number(integer=True, low=1), default=[1],
                            doc="frames between two poses of a character in each band, the nearest band first "
                                "(one more entry than distances, or one for every band)", example="[1, 2, 4]"),
    "share_step": list_of(number(low=0, high=60), default=[],
                          doc="pose sharing in each band, the nearest first (one more entry than distances, or "
                              "one for every band): characters playing the same clips at the same times rounded "
                              "to this step share one sampled and blended pose; 0: each its own. Empty: no sharing",
                          unit="s", example="[0, 0.05, 0.1]"),
    "culling": boolean(True, doc="characters out of the camera's view are neither skinned nor drawn (conservative "
                                 "bounding spheres: the frames are the same; nothing is culled with directional "
                                 "shadows)"),
    "mesh_levels": number(4, integer=True, low=0, high=6,
                          doc="simplified meshes made for each model at load time (each with half the triangles "
                              "of the one before, cached on disk: oslecs.lod); a character is skinned and drawn at "
                              "the coarsest level whose error stays under pixel_error on screen. 0: full detail "
                              "only"),
    "impostor_below_px": number(IMPOSTOR_BELOW_PX, low=0, high=1000,
                                doc="characters whose bounding sphere covers fewer pixels than this (its projected "
                                    "diameter in the output frame) are drawn as camera-facing sprites from an atlas "
                                    "rendered at the first use of each clip (oslecs.impostors), and not skinned; "
                                    "0: never", unit="px"),
    "impostor_share": number(IMPOSTOR_SHARE, low=0, high=1,
                             doc="at most this share of the drawn characters' projected area is drawn as impostors, "
                                 "the smallest characters first (a sprite keeps 80-90% of a small character's "
                                 "silhouette pixels: this bounds what impostors cost a frame)"),
    "pixel_error": number(PIXEL_ERROR, low=0.05, high=20,
                          doc="largest distance, in pixels of the output frame, between a character's mesh level "
                              "and its full mesh (an upper bound measured on the bind pose)", unit="px"),
}, doc="Level of detail by distance from the camera eye, measured every frame. Update-rate optimisation "
       "(oslecs.World.set_update_rate_by_distance): characters farther away are posed less often and hold their "
       "pose in between, carried along with their placement; their clocks keep running. Pose sharing "
       "(oslecs.World.set_pose_sharing_by_distance). The defaults pose everyone every frame, each with its own pose.",
    extra=_detail_extra)

SCENE = Table({
    "scene": Table({
        "name": string("", doc="title"),
        "seed": number(0, integer=True, doc="seed of every random choice not given its own seed"),
        "description": string("", doc="free text"),
        "effects": list_of(string(), default=[], doc="Python files (relative to the scene) whose EFFECT_KINDS "
                                                     "list user effect kinds usable by name below",
                           example='["../examples/custom_effect.py"]'),
    }, doc="The scene as a whole."),
    "models": Table({}, entry=MODEL, doc="Models by name."),
    "crowd": CROWD,
    "obstacles": OBSTACLE,
    "avoidance": AVOIDANCE,
    "camera": CAMERA,
    "level_of_detail": LEVEL_OF_DETAIL,
    "lights": LIGHT,
    "ground": GROUND,
    "output": OUTPUT,
}, doc="A scene file.")


def reference() -> str:
    """The scene-file key reference (docs/scenes.md is this text; a test keeps them equal)."""
    from .schema import reference_markdown

    intro = (
        "Generated from `oslecs/scene_schema.py` by `python -m oslecs.scene_schema > docs/scenes.md`.\n\n"
        "A scene file is TOML. Numbers marked *number or distribution* take a plain number or a seeded\n"
        "per-character distribution: `{uniform = [low, high]}`, `{normal = [mean, std], clip = [low, high]}`\n"
        "(clamped) or `{choice = [a, b, c], weights = [1, 1, 2]}`. Draws depend only on the seed and the\n"
        "character's index in its group, so adding characters does not change the others. Model paths are\n"
        "relative to the scene file, then to the asset root (`--assets DIR`, `OSLECS_ASSETS`, or\n"
        "`../shared/assets` when it exists). Every problem is reported with its key path and line,\n"
        "e.g. `crowd[2].effects[0].amplitude: expected a number or a distribution ..., got \"big\" (line 41)`.\n"
        "The scenes in `scenes/` use every feature.\n"
    )
    text = reference_markdown(SCENE, "Scene file reference")
    head, _, rest = text.partition("\n\n")
    return f"{head}\n\n{intro}\n{rest}"


if __name__ == "__main__":
    print(reference(), end="")

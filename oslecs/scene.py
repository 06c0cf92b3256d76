"""Scene files: read a TOML crowd run, validate every key before work starts, resolve its assets."""

from __future__ import annotations

import math
import os
import re
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ApiError, FormatError, OslecsError, did_you_mean
from .limits import MAX_MAGNITUDE
from .props import PROCEDURAL_PROPS
from .random import Pick
from .scene_schema import SCENE
from .schema import Problem, validate

PROCEDURAL = {"procedural:humanoid"} | {f"procedural:{name}" for name in PROCEDURAL_PROPS}


class SceneError(OslecsError, ValueError):
    """A scene file is invalid: every problem with its key path, the bad value and its line."""

    def __init__(self, path, problems: list):
        self.path = str(path)
        self.problems = problems
        first = problems[0]
        more = f" (and {len(problems) - 1} more problem{'s' * (len(problems) > 2)}; `oslecs validate` lists them)" \
            if len(problems) > 1 else ""
        super().__init__(f"{self.path}: {first}{more}")

    def report(self) -> str:
        """Every problem, one per line."""
        return "\n".join(f"{self.path}: {p}" for p in self.problems)


@dataclass
class Scene:
    """A validated scene: the cleaned document (defaults filled in) and its loaded models."""

    path: Path
    data: dict
    models: dict = field(default_factory=dict)  # name -> oslecs.Model
    model_paths: dict = field(default_factory=dict)  # name -> resolved path or "procedural:..."
    effect_kinds: dict = field(default_factory=dict)  # user effect kinds from [scene] effects, by name
    warnings: list = field(default_factory=list)  # Problems that do not stop the run (implausible retargets)
    agent_models: dict = field(default_factory=dict)  # name -> the model made in place, for agent groups
    gaits: dict = field(default_factory=dict)  # crowd group index -> oslecs.locomotion.Gait (agent groups)
    ground: object = None  # oslecs.ground.HeightField from [ground] heights / heights_file, or None (flat)

    @property
    def crowd(self) -> list:
        return self.data["crowd"]

    @property
    def output(self) -> dict:
        return self.data["output"]


# -- where a key is in the file ------------------------------------------------------------------

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\[\]#]+?)\s*\]\]?\s*(#.*)?$")
_SEGMENT = re.compile(r"([^.\[\]]+)(?:\[(\d+)\])?")


def _norm(name: str) -> str:
    return ".".join(part.strip().strip("\"'") for part in name.split("."))


def locate(source: str, path: str) -> int | None:
    """1-based line of the key ``path`` (``crowd[2].effects[0].amplitude``) in TOML ``source``.

    Follows table headers (``[x]``, ``[[x]]`` counted for indices) and ``key =`` lines; keys
    inside inline tables resolve to the line of the inline table. Best effort: None if lost.
    """
    lines = source.splitlines()
    headers = []
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m:
            headers.append((i, _norm(m.group(2)), m.group(1) == "[["))
    start, stop = 0, len(lines)
    prefix = ""
    found = None
    for seg, index in _SEGMENT.findall(path):
        name = f"{prefix}.{seg}" if prefix else seg
        inside = [h for h in headers if start <= h[0] < stop]
        if index:
            matches = [h for h in inside if h[1] == name and h[2]]
            k = int(index)
            if k < len(matches):
                line = matches[k][0]
                nxt = [h[0] for h in inside if h[0] > line and (h[1] == name or not h[1].startswith(name + "."))]
                start, stop, prefix, found = line, (nxt[0] if nxt else stop), name, line + 1
                continue
            key_line = _key_line(lines, start, stop, inside, seg)
            return key_line if key_line is not None else found
        table = [h for h in inside if h[1] == name and not h[2]]
        if table:
            line = table[0][0]
            nxt = [h[0] for h in inside if h[0] > line and not h[1].startswith(name + ".")]
            start, stop, prefix, found = line, (nxt[0] if nxt else stop), name, line + 1
            continue
        if any(h[1].startswith(name + ".") for h in inside):
            prefix = name
            continue
        key_line = _key_line(lines, start, stop, inside, seg)
        return key_line if key_line is not None else found
    return found


def _key_line(lines, start, stop, headers_inside, key):
    own_end = min([h[0] for h in headers_inside if h[0] > start] + [stop])
    pattern = re.compile(r'^\s*(?:"{0}"|\'{0}\'|{0})\s*='.format(re.escape(key)))
    for i in range(start, own_end):
        if pattern.match(lines[i]):
            return i + 1
    return None


# -- reading and validating ------------------------------------------------------------------------

def default_asset_roots(assets=None) -> list:
    """Asset roots to try, in order: ``assets`` (``--assets``), ``OSLECS_ASSETS``, ``../shared/assets``."""
    if assets:
        return [Path(assets)]
    env = os.environ.get("OSLECS_ASSETS")
    if env:
        return [Path(env)]
    roots = []
    for base in (Path.cwd(), Path(__file__).resolve().parents[1]):
        candidate = base.parent / "shared" / "assets"
        if candidate.is_dir() and candidate.resolve() not in [r.resolve() for r in roots]:
            roots.append(candidate)
    return roots


def resolve_asset(relpath: str, scene_dir: Path, roots: list) -> tuple[Path | None, list]:
    """The first existing of ``relpath`` relative to the scene file, then to each asset root."""
    p = Path(relpath).expanduser()
    tried = [p] if p.is_absolute() else [scene_dir / p] + [r / p for r in roots]
    for candidate in tried:
        if candidate.is_file():
            return candidate, tried
    return None, tried


def read_scene(path: str | os.PathLike, *, assets: str | os.PathLike | None = None, load_models: bool = True) -> Scene:
    """Parse and validate a scene file; raises :class:`SceneError` listing every problem."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "no such scene file" if not path.exists() else "is not a file")
    source = path.read_bytes().decode("utf-8", errors="replace")
    try:
        doc = tomllib.loads(source)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        raise SceneError(path, [Problem("", f"TOML syntax error: {e}", int(m.group(1)) if m else None)]) from None
    problems: list = _non_finite(doc)
    reported = [p.path for p in problems]
    data = validate(doc, SCENE, "", problems)
    problems = problems[:len(reported)] + [p for p in problems[len(reported):] if not _above(p.path, reported)]
    scene = Scene(path=path, data=data)
    if not problems:  # the keys are sound: check across them, then find and load the files
        _check_references(scene, problems)
        _resolve(scene, problems, assets, load_models)
    for p in problems + scene.warnings:
        if p.line is None:
            p.line = locate(source, p.path)
    if problems:
        raise SceneError(path, problems)
    return scene


def _non_finite(value, path="") -> list:
    """A problem for every nan or inf in the parsed document (TOML has them; no key takes one), and
    for every float beyond :data:`~oslecs.limits.MAX_MAGNITUDE`."""
    if isinstance(value, float) and not math.isfinite(value):
        return [Problem(path, f"expected a finite number, got {value}")]
    if isinstance(value, float) and abs(value) > MAX_MAGNITUDE:
        return [Problem(path, f"expected a number of magnitude at most {MAX_MAGNITUDE:g} (the world computes in "
                              f"float32), got {value:g}")]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _non_finite(v, f"{path}.{k}" if path else k)]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _non_finite(v, f"{path}[{i}]")]
    return []


def _above(path: str, reported: list) -> bool:
    """``path`` is one of ``reported`` or holds one of them (its problem is theirs, said already)."""
    return any(r == path or r.startswith(path + ".") or r.startswith(path + "[") for r in reported)


def _did_you_mean(word, options):
    return did_you_mean(word, options, 0.5)


def _check_references(scene: Scene, problems: list) -> None:
    """Checks across keys that need no file: the models groups name, carry rings, the output."""
    data = scene.data
    if not data["crowd"]:
        problems.append(Problem("crowd", "a scene needs at least one [[crowd]] group"))
    for i, group in enumerate(data["crowd"]):
        if group["model"] not in data["models"]:
            problems.append(Problem(f"crowd[{i}].model", f"no model named {group['model']!r} in [models]"
                                                         f"{_did_you_mean(group['model'], data['models'])}"))
        for k, att in enumerate(group["attachments"]):
            if att["model"] not in data["models"]:
                problems.append(Problem(f"crowd[{i}].attachments[{k}].model",
                                        f"no model named {att['model']!r} in [models]"
                                        f"{_did_you_mean(att['model'], data['models'])}"))
    _check_carry_cycles(data["crowd"], problems)
    if not problems:
        from .scene_agents import check_agents

        check_agents(data, problems)
    cam = data["camera"]
    if cam["mode"] == "follow" and data["crowd"]:
        if cam["group"] >= len(data["crowd"]):
            problems.append(Problem("camera.group", f"the scene has {len(data['crowd'])} crowd group(s) (0 to "
                                                    f"{len(data['crowd']) - 1}), got {cam['group']}"))
        elif cam["member"] >= data["crowd"][cam["group"]]["count"]:
            problems.append(Problem("camera.member", f"crowd group {cam['group']} has "
                                                     f"{data['crowd'][cam['group']]['count']} characters, got "
                                                     f"{cam['member']}"))


def _resolve(scene: Scene, problems: list, assets, load_models: bool) -> None:
    """The file work: find each model (and texture), load the used ones with their retargets,
    load the effect plugins; then check the groups against the loaded models."""
    data = scene.data
    roots = default_asset_roots(assets)
    used = {g["model"] for g in data["crowd"]} | {a["model"] for g in data["crowd"] for a in g["attachments"]}
    for name, spec in data["models"].items():
        if spec is None or name not in used and not load_models:
            continue
        where = f"models.{name}.path"
        if spec["path"] in PROCEDURAL:
            scene.model_paths[name] = spec["path"]
        elif spec["path"].startswith("procedural:"):
            problems.append(Problem(where, f"unknown procedural model {spec['path']!r}; known: "
                                           f"{', '.join(sorted(PROCEDURAL))}"))
            continue
        else:
            found, tried = resolve_asset(spec["path"], scene.path.parent, roots)
            if found is None:
                problems.append(Problem(where, f"model file not found; tried: {', '.join(map(str, tried))}"
                                               + ("" if roots else " (no asset root: pass --assets DIR or set "
                                                                    "OSLECS_ASSETS)")))
                continue
            scene.model_paths[name] = found
        if spec.get("texture"):
            tex, tried = resolve_asset(spec["texture"], scene.path.parent, roots)
            if tex is None:
                problems.append(Problem(f"models.{name}.texture", f"image not found; tried: {', '.join(map(str, tried))}"))
            else:
                spec["texture"] = str(tex)
        if load_models and name in used:
            try:
                model = _load_model(scene.model_paths[name])
            except OslecsError as e:
                problems.append(Problem(where, f"cannot load the model: {e}"))
                continue
            model = _retextured(model, spec["texture"]) if spec.get("texture") else model
            for k, rt in enumerate(spec.get("retarget") or []):
                model = _retargeted(model, rt, f"models.{name}.retarget[{k}]", scene, roots, problems)
            if spec["skinning"] != "linear":
                from .model import with_skinning

                model = with_skinning(model, spec["skinning"])
            levels = data["level_of_detail"]["mesh_levels"]
            if levels:
                from .lod import with_mesh_levels

                model = with_mesh_levels(model, levels)
            scene.models[name] = model
    for k, plugin in enumerate(data["scene"]["effects"]):
        _load_effect_plugin(scene, plugin, f"scene.effects[{k}]", problems)
    _ground(scene, problems)
    if not problems and load_models:
        for i, group in enumerate(data["crowd"]):
            _check_group(scene, i, group, problems)
            if group["agents"] is not None and not problems:
                _gait(scene, i, group, problems)


def _ground(scene, problems) -> None:
    """``[ground]`` heights or heights_file as ``scene.ground`` (a HeightField; None: flat)."""
    from .ground import HeightField

    spec = scene.data["ground"]
    heights, where = spec["heights"], "ground.heights"
    if spec["heights_file"] is not None:
        where = "ground.heights_file"
        path = Path(spec["heights_file"])
        path = path if path.is_absolute() else scene.path.parent / path
        try:
            if path.suffix.lower() == ".npy":
                heights = np.load(path, allow_pickle=False)
            else:
                heights = np.loadtxt(path, delimiter="," if path.suffix.lower() == ".csv" else None, ndmin=2)
        except FileNotFoundError:
            problems.append(Problem(where, f"no such file: {path}"))
            return
        except (OSError, ValueError) as e:
            problems.append(Problem(where, f"cannot read a grid of heights from {path}: {e}"))
            return
    if heights is None:
        return
    h = np.asarray(heights, np.float64) if np.size(heights) else np.zeros((0, 0))
    origin = spec["origin"]
    if origin is None and h.ndim == 2:
        origin = [-(h.shape[1] - 1) * spec["spacing"] / 2, -(h.shape[0] - 1) * spec["spacing"] / 2]
    try:
        scene.ground = HeightField(h, origin=origin or (0.0, 0.0), spacing=spec["spacing"])
    except ApiError as e:
        problems.append(Problem(where, str(e)))


def _gait(scene, i, group, problems) -> None:
    """The group's gait, on its model made in place (both kept on the scene)."""
    from . import locomotion
    from .errors import ApiError

    name = group["model"]
    model = scene.agent_models.get(name)
    if model is None:
        model = scene.agent_models[name] = locomotion.in_place(scene.models[name])
    spec = group["agents"]["gait"]
    scale = scene.data["models"][name]["scale"]
    idle = ... if spec["idle"] is None else (spec["idle"] or None)
    speeds = None if spec["speeds"] is None else [v / scale for v in spec["speeds"]]
    for j, other in scene.gaits.items():  # an earlier group of the model: its gait, if it is the same
        if other.model is model:
            if scene.data["crowd"][j]["agents"]["gait"] != spec:
                problems.append(Problem(f"crowd[{i}].agents.gait", f"crowd[{j}] plays another gait with model "
                                                                   f"{name!r}; groups of one model share one gait"))
            else:
                scene.gaits[i] = other
            return
    try:
        scene.gaits[i] = locomotion.gait(model, idle=idle, cycles=spec["cycles"], speeds=speeds)
    except ApiError as e:
        problems.append(Problem(f"crowd[{i}].agents.gait", str(e).removeprefix("gait: ")))


def _check_effect_value(kind: str, key: str, value, size: int, option: bool, where: str, problems: list) -> None:
    """A parameter of ``size`` numbers takes a number or a distribution (size 1) or a list of
    ``size`` numbers (a number is given to every component); an option takes exactly its shape."""
    if isinstance(value, list):
        if len(value) != size:
            want = f"a list of {size} numbers" if size > 1 else "a number" + ("" if option else " or a distribution")
            problems.append(Problem(where, f"effect {kind!r}: {key} expects {want}, got {len(value)} numbers"))
    elif option and size > 1:
        problems.append(Problem(where, f"effect {kind!r}: the option {key} expects a list of {size} numbers"))
    elif option and not isinstance(value, float):
        problems.append(Problem(where, f"effect {kind!r}: the option {key} is one number for the whole group, not "
                                       "a distribution"))


def _check_carry_cycles(crowd, problems):
    """Models carrying each other in a ring (or themselves) cannot be ordered: report where."""
    edges = {}
    for g in crowd:
        for a in g["attachments"]:
            edges.setdefault(g["model"], set()).add(a["model"])

    def reaches(start, goal):
        seen, todo = set(), [start]
        while todo:
            m = todo.pop()
            if m == goal:
                return True
            if m not in seen:
                seen.add(m)
                todo.extend(edges.get(m, ()))
        return False

    for i, g in enumerate(crowd):
        for k, a in enumerate(g["attachments"]):
            if reaches(a["model"], g["model"]):
                what = "itself" if a["model"] == g["model"] else f"{a['model']!r}, which carries it back"
                problems.append(Problem(f"crowd[{i}].attachments[{k}].model",
                                        f"model {g['model']!r} cannot carry {what}: attachments between models "
                                        "must not form a cycle"))


def _load_effect_plugin(scene, plugin, where, problems):
    """Import a user's Python file and take the EffectKinds listed in its ``EFFECT_KINDS``."""
    import runpy

    from .effects import EffectKind

    path = Path(plugin) if Path(plugin).is_absolute() else scene.path.parent / plugin
    if not path.is_file():
        problems.append(Problem(where, f"effect plug-in not found; tried: {path}"))
        return
    try:
        namespace = runpy.run_path(str(path), run_name="oslecs_scene_effects")
    except Exception as e:  # the user's code: report it, do not crash
        problems.append(Problem(where, f"importing {path} failed: {type(e).__name__}: {e}"))
        return
    kinds = namespace.get("EFFECT_KINDS")
    if not isinstance(kinds, (list, tuple)) or not all(isinstance(k, EffectKind) for k in kinds):
        problems.append(Problem(where, f"{path} must define EFFECT_KINDS, a list of oslecs.effects.EffectKind"))
        return
    for kind in kinds:
        scene.effect_kinds[kind.name] = kind


def _retargeted(model, spec, where, scene, roots, problems):
    """``model`` with the clips of ``spec["source"]`` retargeted onto it (problems reported, not raised)."""
    from .jointmap import auto_map
    from .retarget import RetargetWarning, retarget, with_clip

    found, tried = resolve_asset(spec["source"], scene.path.parent, roots)
    if found is None:
        problems.append(Problem(f"{where}.source", f"motion file not found; tried: {', '.join(map(str, tried))}"))
        return model
    try:
        source = _load_model(found)
    except OslecsError as e:
        problems.append(Problem(f"{where}.source", f"cannot load the motion: {e}"))
        return model
    clips = [spec["clip"]] if spec["clip"] else list(source.clips)
    if spec["clip"] and spec["clip"] not in source.clips:
        problems.append(Problem(f"{where}.clip", f"{found.name} has no clip {spec['clip']!r}"
                                                 f"{_did_you_mean(spec['clip'], source.clips)}; its clips: "
                                                 f"{', '.join(source.clips)}"))
        return model
    bad = False
    for target_joint, source_joint in spec["map"].items():
        if target_joint not in model.skeleton.names:
            problems.append(Problem(f"{where}.map.{target_joint}", f"the model has no joint {target_joint!r}"
                                                                   f"{_did_you_mean(target_joint, model.skeleton.names)}"))
            bad = True
        if source_joint is not None and source_joint not in source.skeleton.names:
            problems.append(Problem(f"{where}.map.{target_joint}", f"{found.name} has no joint {source_joint!r}"
                                                                   f"{_did_you_mean(source_joint, source.skeleton.names)}"))
            bad = True
    if bad:
        return model
    try:
        for clip in clips:
            joint_map = auto_map(source, model, overrides=spec["map"], source_clip=clip)
            name = spec["name"] if spec["name"] and len(clips) == 1 else clip
            with warnings.catch_warnings(record=True) as seen:
                warnings.simplefilter("always", RetargetWarning)
                model = with_clip(model, retarget(source, clip, model, joint_map, name=name, spread=spec["spread"],
                                                  plant_feet=spec["plant_feet"]))
            for w in seen:
                if issubclass(w.category, RetargetWarning):
                    (problems if spec["strict"] else scene.warnings).append(
                        Problem(where, str(w.message) + (" (strict = true)" if spec["strict"] else "")))
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    except OslecsError as e:
        problems.append(Problem(where, f"cannot retarget {found.name} onto the model: {e}"))
    return model


def _retextured(model, image_path):
    """The model with every primitive's base-colour texture replaced by ``image_path``."""
    from dataclasses import replace

    from .model import Material, Texture

    tex = Texture(name=Path(image_path).name, path=str(image_path))
    prims = tuple(replace(p, material=replace(p.material or Material(name="material"), texture=tex))
                  for p in model.mesh.primitives)
    return replace(model, mesh=replace(model.mesh, primitives=prims))


def _load_model(path):
    """A model file through oslecs.load, a procedural model, or any other mesh trimesh reads as a prop."""
    from .formats import LOADERS, load
    from .props import procedural_prop, prop_from_mesh

    if path == "procedural:humanoid":
        from .humanoid import humanoid

        return humanoid()
    if str(path).startswith("procedural:"):
        return procedural_prop(str(path).split(":", 1)[1])
    if Path(path).suffix.lower() not in LOADERS:
        return prop_from_mesh(path)
    return load(path)


def _check_group(scene, i, group, problems):
    from .effects_library import BUILTIN_EFFECTS

    known_effects = {**BUILTIN_EFFECTS, **scene.effect_kinds}
    model = scene.models.get(group["model"])
    if model is None:
        return
    clips = model.clips
    base = f"crowd[{i}]"

    def check_clip(name, where):
        if name is not None and name not in clips:
            problems.append(Problem(where, f"model {group['model']!r} has no clip {name!r}{_did_you_mean(name, clips)}"
                                           f"; its clips: {', '.join(clips) or '(none)'}"))

    def check_joint(name, where):
        if name not in model.skeleton.names:
            problems.append(Problem(where, f"model {group['model']!r} has no joint {name!r}"
                                           f"{_did_you_mean(name, model.skeleton.names)}"))

    def check_mask(mask, where):
        if mask is not None:
            for j in mask.joints:
                check_joint(j, where)

    for k, name in enumerate(group["locomotion"]["clips"] or []):
        check_clip(name, f"{base}.locomotion.clips[{k}]")
    morphs = model.mesh.morphs.names if model.mesh.morphs is not None else ()
    for name in group["morph"] or {}:
        if name not in morphs:
            problems.append(Problem(f"{base}.morph.{name}", f"model {group['model']!r} has no morph target {name!r}"
                                                            f"{_did_you_mean(name, morphs)}; its morph targets: "
                                                            f"{', '.join(morphs) or '(none)'}"))
    clip = group["clip"]
    if isinstance(clip, Pick):
        for k, name in enumerate(clip.items):
            check_clip(name, f"{base}.clip.choice[{k}]")
    else:
        check_clip(clip, f"{base}.clip")
    for k, layer in enumerate(group["layers"]):
        check_clip(layer["clip"], f"{base}.layers[{k}].clip")
        check_mask(layer["mask"], f"{base}.layers[{k}].mask")
    for k, action in enumerate(group["actions"]):
        check_clip(action["clip"], f"{base}.actions[{k}].clip")
        check_mask(action["mask"], f"{base}.actions[{k}].mask")
    for k, effect in enumerate(group["effects"]):
        where = f"{base}.effects[{k}]"
        kind = known_effects.get(effect["kind"])
        if kind is None:
            problems.append(Problem(f"{where}.kind", f"unknown effect {effect['kind']!r}"
                                                     f"{_did_you_mean(effect['kind'], known_effects)}; known: "
                                                     f"{', '.join(sorted(known_effects))}"))
            continue
        names = [p.name for p in kind.params] + [o.name for o in kind.options]
        sizes = {p.name: p.size for p in kind.params} | {o.name: int(np.size(o.default)) for o in kind.options}
        for key, value in effect["params"].items():
            if key not in names:
                problems.append(Problem(f"{where}.{key}", f"effect {kind.name!r} has no parameter {key!r}"
                                                          f"{_did_you_mean(key, names)}; its parameters: "
                                                          f"{', '.join(names)}"))
                continue
            _check_effect_value(kind.name, key, value, sizes[key], key not in {p.name for p in kind.params},
                                f"{where}.{key}", problems)
        for j in effect["joints"] or []:
            check_joint(j, f"{where}.joints")
        if effect["subtree"] is not None:
            check_joint(effect["subtree"], f"{where}.subtree")
    feet = group["feet"]
    for k, leg in enumerate(feet["legs"] or []):
        if len(leg) not in (3, 4):
            problems.append(Problem(f"{base}.feet.legs[{k}]", f"expected [upper, lower, foot] or with the toe, "
                                                              f"got {len(leg)} names"))
        for name in leg:
            check_joint(name, f"{base}.feet.legs[{k}]")
    if feet["plant"] is True and not feet["legs"]:
        from .feet import leg_chains

        try:
            leg_chains(model)
        except ApiError as e:
            problems.append(Problem(f"{base}.feet.plant", f"{e}; or give feet.legs"))
    for k, att in enumerate(group["attachments"]):
        where = f"{base}.attachments[{k}]"
        check_joint(att["joint"], f"{where}.joint")
        prop = scene.models.get(att["model"])
        if prop is not None and att["clip"] is not None and att["clip"] not in prop.clips:
            problems.append(Problem(f"{where}.clip", f"model {att['model']!r} has no clip {att['clip']!r}"
                                                     f"{_did_you_mean(att['clip'], prop.clips)}; its clips: "
                                                     f"{', '.join(prop.clips) or '(none)'}"))

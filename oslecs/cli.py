"""The ``oslecs`` command line: ``run``, ``validate``, ``trajectories``, ``info``, ``retarget`` and ``bench``."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
from pathlib import Path

from . import interrupts
from .errors import OslecsError

EXAMPLES = {
    "run": "examples:\n  oslecs run scenes/demo.toml\n  oslecs run scenes/fox_blend.toml --out fox.mp4 --frames 0:90 "
           "--resolution 640x360\n  oslecs run scenes/random_crowd.toml --workers 2 --out crowd.mp4",
    "validate": "example:\n  oslecs validate scenes/demo.toml",
    "trajectories": "example:\n  oslecs trajectories scenes/evacuation.toml --out evacuation_paths.png",
    "info": "example:\n  oslecs info ../shared/assets/gltf/khronos/Fox.glb",
    "bench": "examples:\n  oslecs bench --sizes 1 100 1000 --frames 50 --out benchmarks/results/latest.json\n"
             "  oslecs bench --propagation --characters 1000 --joints 19 31 100",
    "retarget": "examples:\n  oslecs retarget ../shared/assets/bvh/cmu_motionbuilder/walk.bvh "
                "../shared/assets/gltf/khronos/CesiumMan.glb --print-map\n"
                "  oslecs retarget ../shared/assets/bvh/cmu_3dsmax/131_01.bvh humanoid --out walk_humanoid.bvh\n"
                "  oslecs retarget walk.bvh CesiumMan.glb --map leg_joint_L_5= --out cesium_walk.glb\n"
                "  oslecs retarget ../shared/assets/bvh/cmu_motionbuilder/walk.bvh "
                "../shared/assets/gltf/quaternius/KnightCharacter.glb --preview knight_walk.mp4 --strict",
}


def _info(args) -> int:
    from .formats import load

    model = load(args.file)
    print(describe(model, joints=not args.brief))
    return 0


def _validate(args) -> int:
    from .limits import format_bytes
    from .runner import check_output, check_resources

    scene = _read_or_report(args)
    if scene is None:
        return 2
    _print_warnings(scene)
    need = check_resources(scene, max_memory=args.max_memory)
    check_output(scene.output["path"])
    groups = scene.crowd
    print(f"{args.scene}: ok: {len(groups)} crowd group(s), {sum(g['count'] for g in groups)} characters, "
          f"models {', '.join(scene.models)}, about {format_bytes(need)} of memory"
          + (f"; {len(scene.warnings)} warning(s)" if scene.warnings else ""))
    return 0


def _read_or_report(args):
    """``args.scene`` read and validated, or None after printing every problem (one per line)."""
    from .scene import SceneError, read_scene

    try:
        return read_scene(args.scene, assets=args.assets)
    except SceneError as e:
        print(e.report(), file=sys.stderr)
        return None


def _trajectories(args) -> int:
    from .trajectories import plot

    scene = _read_or_report(args)
    if scene is None:
        return 2
    if args.seconds is not None and not 0 < args.seconds <= 3600:
        raise SystemExit("oslecs trajectories: --seconds must be above 0 and at most 3600")
    print(f"wrote {plot(scene, args.out, args.seconds)}")
    return 0


def _print_warnings(scene) -> None:
    for w in scene.warnings:
        print(f"{scene.path}: warning: {w}", file=sys.stderr)


def _run(args) -> int:
    from .runner import parse_frames, parse_resolution, run_scene
    from .scene import read_scene

    frames = parse_frames(args.frames) if args.frames else None
    resolution = parse_resolution(args.resolution) if args.resolution else None
    scene = read_scene(args.scene, assets=args.assets)
    _print_warnings(scene)
    if args.workers is not None or args.scheduler is not None:
        from .distributed import format_report, run_distributed

        report = run_distributed(scene, out=args.out, frames=frames, resolution=resolution, workers=args.workers,
                                 scheduler=args.scheduler, chunk_frames=args.chunk_frames, assets=args.assets,
                                 ship_assets=args.ship_assets, quiet=args.quiet)
        if not args.quiet:
            print(format_report(report))
        return 0
    if args.chunk_frames is not None or args.ship_assets:
        from .errors import ApiError

        raise ApiError(f"{'--chunk-frames' if args.chunk_frames is not None else '--ship-assets'}: only with "
                       "--workers N or --scheduler ADDRESS")
    summary = run_scene(scene, out=args.out, frames=frames, resolution=resolution, quiet=args.quiet,
                        max_memory=args.max_memory)
    if not args.quiet:
        print(f"wrote {summary['output']}: {summary['frames']} frames of {summary['characters']} characters in "
              f"{summary['total_s']:.1f} s; per frame: animation {summary['animation']:.1f} ms, rendering "
              f"{summary['rendering']:.1f} ms, encoding {summary['encoding']:.1f} ms (set-up {summary['build_ms']:.0f} ms)")
    return 0


def _load_model(path):
    """A model file, or ``humanoid`` for the procedural humanoid."""
    from .formats import load

    if str(path) == "humanoid" and not os.path.exists(path):
        from .humanoid import humanoid

        return humanoid()
    return load(path)


def _retarget(args) -> int:
    from .errors import ApiError
    from .jointmap import auto_map
    from .runner import check_output

    out = args.out
    if out and not out.lower().endswith((".bvh", ".glb")):
        raise ApiError(f"--out {out!r}: expected a .bvh or .glb file name")
    if out:
        check_output(out)  # before the work, not after it
    if args.preview:
        from .video import WRITER_EXTENSIONS

        if Path(args.preview).suffix.lower() not in WRITER_EXTENSIONS:
            raise ApiError(f"--preview {args.preview!r}: expected a .mp4 or .gif file, or a folder name (PNG frames)")
        check_output(args.preview)
    overrides = {}
    for item in args.map or []:
        if "=" not in item:
            raise ApiError(f"--map {item!r}: expected TARGET=SOURCE (or TARGET= to leave the target joint unmapped)")
        t, src = item.split("=", 1)
        overrides[t.strip()] = src.strip() or None
    source = _load_model(args.source)
    target = _load_model(args.target)
    if out and out.lower().endswith(".glb") and not str(target.source).lower().endswith(".glb"):
        raise ApiError(f"--out {out!r}: a .glb output copies a .glb target, and {args.target} is not one; use .bvh")
    if not source.clips:
        raise ApiError(f"{args.source}: the source has no clips to retarget")
    clip = args.clip if args.clip is not None else next(iter(source.clips))
    if clip not in source.clips:
        raise ApiError(f"--clip {clip!r}: {source.name!r} has no such clip; its clips: {', '.join(source.clips)}")
    if args.fps is not None and not args.fps > 0:
        raise ApiError(f"--fps {args.fps}: expected a positive number")
    joint_map = auto_map(source, target, overrides, source_clip=clip)
    if args.print_map:
        print(joint_map.describe())
        if not out and not args.preview:
            return 0
    from .retarget import retarget, with_clip
    from .retarget_quality import format_quality, problems, quality

    result = retarget(source, clip, target, joint_map, name=args.name, fps=args.fps, plant_feet=not args.no_plant,
                      check=False)
    print(f"retargeted {source.name}:{clip} onto {target.name}: clip {result.name!r}, {result.frame_count} frames, "
          f"{result.duration:.3g} s")
    q = quality(source, clip, target, result, joint_map)
    print(format_quality(q, with_problems=False))
    found = problems(q)
    if found:
        text = f"{source.name}:{clip} onto {target.name} looks implausible: " + "; ".join(found)
        if args.strict:
            raise ApiError(text + " (--strict: nothing written)")
        print(f"oslecs retarget: warning: {text}", file=sys.stderr)
    if out:
        from .export import save_bvh, save_gltf_animation

        if out.lower().endswith(".bvh"):
            save_bvh(with_clip(target, result), result, out)
        else:
            save_gltf_animation(target, result, out)
        print(f"wrote {out}")
    if args.preview:
        from .retarget_preview import preview

        summary = preview(source, clip, target, result, args.preview, joint_map=joint_map)
        print(f"wrote {summary['output']}: {summary['frames']} frames, the source's skeleton (left) beside "
              f"{target.name} (right)")
    return 0


def describe(model, joints: bool = True) -> str:
    """Human-readable summary of a model: joints, clips, meshes."""
    sk, mesh = model.skeleton, model.mesh
    lines = [f"{model.name}  ({model.source})",
             f"  format: {model.metadata.get('format', '?')}, units: {model.units}, up axis: {model.up_axis}",
             f"  joints: {sk.num_joints}"]
    if joints:
        depth = [0] * sk.num_joints
        for j, p in enumerate(sk.parents):
            depth[j] = 0 if p < 0 else depth[p] + 1
            lines.append(f"    {j:4d} {'  ' * depth[j]}{sk.names[j]}")
    lines.append(f"  clips: {len(model.clips)}")
    for name, clip in model.clips.items():
        morphed = sum(len(t.channels) for t in clip.morph)
        lines.append(f"    {name}: {clip.duration:.4g} s, {clip.frame_count} frames, "
                     f"{len(clip.animated_joints)} joints animated" + (f", {morphed} morph weights" if morphed else ""))
    lines.append(f"  mesh: {mesh.num_vertices} vertices, {mesh.num_triangles} triangles, "
                 f"{len(mesh.primitives)} primitives, up to {mesh.max_influences} influences per vertex")
    for p in mesh.primitives:
        tex = f", texture {p.material.texture.name or p.material.texture.path}" if p.material and p.material.texture else ""
        lines.append(f"    {p.name}: {p.vertex_count} vertices, {len(p.triangles)} triangles{tex}")
    morphs = mesh.morphs
    if morphs is not None:
        lines.append(f"  morph targets: {morphs.count} (moving {len(morphs.touched())} of the {mesh.num_vertices} "
                     "vertices)")
        for m, name in enumerate(morphs.names):
            moved = int(morphs.offsets[m + 1] - morphs.offsets[m])
            lines.append(f"    {name}: {moved} vertices, default weight {float(morphs.defaults[m]):.3g}")
    return "\n".join(lines)


def _harness():
    """The benchmark harness (``benchmarks/harness.py``) of the source checkout this oslecs runs
    from, or None: it is not installed with the package."""
    root = Path(__file__).resolve().parents[1]
    if not (root / "benchmarks" / "harness.py").is_file():
        return None
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module("benchmarks.harness")


def _bench(args) -> int:
    harness = _harness()
    if harness is None:
        raise OslecsError("bench runs the benchmark harness of a source checkout (benchmarks/ beside oslecs/), "
                          "which an installed package does not include")
    return harness.run_from_args(args)


def _bytes(text: str) -> int:
    from .limits import parse_bytes

    try:
        return parse_bytes(text)
    except (ValueError, IndexError):
        raise argparse.ArgumentTypeError(f"expected a size such as 8G, 512M or 2000000 (bytes), got {text!r}") \
            from None


def _memory_option(p) -> None:
    p.add_argument("--max-memory", metavar="SIZE", type=_bytes,
                   help="refuse a run estimated to need more memory than this (e.g. 8G, 512M; default: the "
                        "memory available on this machine)")


def build_parser(bench_options: bool = True) -> argparse.ArgumentParser:
    """The parser; ``bench_options=False`` leaves out ``bench``'s options (they import the
    benchmark harness, which no other command needs)."""
    parser = argparse.ArgumentParser(prog="oslecs", description="Animate and render crowds of skinned characters.")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="print the library's diagnostics on stderr (-vv: more)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("run", help="render a scene file to video",
                       description="Render a scene file (TOML) offscreen to MP4, GIF or PNG frames.",
                       epilog=EXAMPLES["run"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene file (.toml)")
    p.add_argument("--out", help="output file (.mp4, .gif, or a folder for PNG frames); default: the scene's")
    p.add_argument("--frames", metavar="A:B", help="render frames A (inclusive) to B (exclusive)")
    p.add_argument("--resolution", metavar="WxH", help="frame size in pixels, e.g. 640x360")
    p.add_argument("--assets", metavar="DIR", help="asset root for model paths (default: $OSLECS_ASSETS or "
                                                   "../shared/assets)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--workers", type=int, metavar="N", help="render on a local Dask cluster of N single-threaded "
                                                           "worker processes (frames identical to one process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="render on the Dask cluster at ADDRESS, e.g. "
                                                          "tcp://10.0.0.5:8786 (workers need the model files)")
    p.add_argument("--chunk-frames", type=int, metavar="K", help="frames a worker renders at a time (default: "
                                                                 "about four chunks a worker, at most 60)")
    p.add_argument("--ship-assets", action="store_true", help="send the workers the files the scene reads "
                                                              "(no shared file system needed)")
    _memory_option(p)
    p.set_defaults(func=_run)
    p = sub.add_parser("validate", help="check a scene file without rendering",
                       description="Check a scene file: every key, value, model file, clip and joint name. Prints "
                                   "each problem with its key path and line.",
                       epilog=EXAMPLES["validate"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene file (.toml)")
    p.add_argument("--assets", metavar="DIR", help="asset root for model paths")
    _memory_option(p)
    p.set_defaults(func=_validate)
    p = sub.add_parser("trajectories", help="plot a scene's agents' paths (no rendering)",
                       description="Simulate a scene's agents (no rendering) and plot their paths over the "
                                   "obstacles, seen from above.",
                       epilog=EXAMPLES["trajectories"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene file (.toml) with [crowd.agents]")
    p.add_argument("--out", required=True, help="image file (.png, .svg or .pdf)")
    p.add_argument("--seconds", type=float, help="simulated time (default: the scene's duration)")
    p.add_argument("--assets", metavar="DIR", help="asset root for model paths")
    p.set_defaults(func=_trajectories)
    p = sub.add_parser("info", help="print a model's joints, clips and mesh sizes",
                       description="Load a BVH, glTF/GLB or MD5 file and print its joints, clips and mesh sizes.",
                       epilog=EXAMPLES["info"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="a .bvh, .glb, .gltf, .md5mesh or .md5anim file")
    p.add_argument("--brief", action="store_true", help="leave out the joint list")
    p.set_defaults(func=_info)
    p = sub.add_parser("bench", help="measure every stage at several crowd sizes",
                       description="Run the benchmark harness: median time per stage per frame after warm-up, "
                                   "for each crowd size; prints a table and writes JSON, Markdown tables and a plot.",
                       epilog=EXAMPLES["bench"], formatter_class=argparse.RawDescriptionHelpFormatter)
    harness = _harness() if bench_options else None
    if harness is not None:
        harness.add_arguments(p)
    p.set_defaults(func=_bench, harness=harness is not None)
    p = sub.add_parser("retarget", help="retarget a clip from one skeleton onto another",
                       description="Retarget a clip of SOURCE onto the skeleton of TARGET (a model file, or "
                                   "'humanoid' for the procedural one) with an automatic joint map, planted feet "
                                   "held by IK; prints the quality measures (and a warning naming the joints when "
                                   "the result looks implausible), optionally the map with its confidences, and "
                                   "saves the result or a side-by-side preview video.",
                       epilog=EXAMPLES["retarget"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="model with the clip (.bvh, .glb/.gltf, .md5mesh)")
    p.add_argument("target", help="model to animate, or 'humanoid'")
    p.add_argument("--clip", help="source clip (default: its first)")
    p.add_argument("--print-map", action="store_true",
                   help="print the joint map and what it left unmapped (and stop, unless --out is given)")
    p.add_argument("--map", action="append", metavar="TARGET=SOURCE",
                   help="override one pair (TARGET= leaves the target joint unmapped); repeatable")
    p.add_argument("--out", metavar="FILE", help="save the retargeted clip: .bvh (target skeleton) or .glb "
                                                 "(a copy of a .glb target with the clip appended)")
    p.add_argument("--name", help="name of the retargeted clip (default CLIP@TARGET)")
    p.add_argument("--fps", type=float, help="sample rate (default: the source's key times)")
    p.add_argument("--preview", metavar="VIDEO", help="render the source's skeleton beside the retargeted "
                                                      "character: .mp4, .gif or a folder for PNG frames")
    p.add_argument("--strict", action="store_true",
                   help="an implausible result (buried, folded, feet off the ground, limbs astray) is an error "
                        "(exit 2, nothing written) instead of a warning")
    p.add_argument("--no-plant", action="store_true", help="do not lock planted feet (no foot IK)")
    p.set_defaults(func=_retarget)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(bench_options="bench" in argv)
    args, unknown = parser.parse_known_args(argv)
    if unknown and getattr(args, "harness", True):  # (bench without its harness says why instead)
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    log, handler = logging.getLogger("oslecs"), None
    if args.verbose:  # the library's diagnostics (its loggers, not other libraries'): -v what, -vv detail
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
        log.addHandler(handler)
        level = log.level
        log.setLevel(logging.INFO if args.verbose == 1 else logging.DEBUG)
    try:
        with interrupts.install():  # SIGTERM and SIGHUP stop the command as Ctrl-C does
            return args.func(args)
    except OslecsError as e:
        print(f"oslecs {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        signum = getattr(e, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        print(f"oslecs {args.command}: interrupted ({name}); nothing written", file=sys.stderr)
        return 128 + int(signum)
    except Exception as e:  # an internal error: say so in one line, with the traceback on request
        if os.environ.get("OSLECS_DEBUG"):
            raise
        print(f"oslecs {args.command}: internal error: {type(e).__name__}: {e} (set OSLECS_DEBUG=1 for the "
              f"traceback)", file=sys.stderr)
        return 1
    finally:
        if handler is not None:
            log.removeHandler(handler)
            log.setLevel(level)

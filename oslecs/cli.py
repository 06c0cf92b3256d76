"""The ``oslecs`` command line: ``info`` now; ``run``, ``validate`` and ``bench`` build on it."""

from __future__ import annotations

import argparse
import sys

from .errors import OslecsError

EXAMPLES = {
    "info": "example:\n  oslecs info ../shared/assets/gltf/khronos/Fox.glb",
    "bench": "example:\n  oslecs bench --sizes 1 100 1000 --frames 50 --out benchmarks/results/latest.json",
}


def _info(args) -> int:
    from .formats import load

    model = load(args.file)
    print(describe(model, joints=not args.brief))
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
        lines.append(f"    {name}: {clip.duration:.4g} s, {clip.frame_count} frames, "
                     f"{len(clip.animated_joints)} joints animated")
    lines.append(f"  mesh: {mesh.num_vertices} vertices, {mesh.num_triangles} triangles, "
                 f"{len(mesh.primitives)} primitives, up to {mesh.max_influences} influences per vertex")
    for p in mesh.primitives:
        tex = f", texture {p.material.texture.name or p.material.texture.path}" if p.material and p.material.texture else ""
        lines.append(f"    {p.name}: {p.vertex_count} vertices, {len(p.triangles)} triangles{tex}")
    return "\n".join(lines)


def _bench(args) -> int:
    from .bench import run_from_args

    return run_from_args(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="oslecs", description="Animate and render crowds of skinned characters.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("info", help="print a model's joints, clips and mesh sizes",
                       description="Load a BVH, glTF/GLB or MD5 file and print its joints, clips and mesh sizes.",
                       epilog=EXAMPLES["info"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="a .bvh, .glb, .gltf, .md5mesh or .md5anim file")
    p.add_argument("--brief", action="store_true", help="leave out the joint list")
    p.set_defaults(func=_info)
    p = sub.add_parser("bench", help="measure every stage at several crowd sizes",
                       description="Run the benchmark harness: median time per stage per frame after warm-up, "
                                   "for each crowd size; prints a table and writes JSON.",
                       epilog=EXAMPLES["bench"], formatter_class=argparse.RawDescriptionHelpFormatter)
    from .bench import add_arguments

    add_arguments(p)
    p.set_defaults(func=_bench)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except OslecsError as e:
        print(f"oslecs {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"oslecs {args.command}: interrupted", file=sys.stderr)
        return 130

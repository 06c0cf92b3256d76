"""Rendering a scene on a Dask cluster, frame-identical to one process (``oslecs run --workers N``).

The run's frames are split into chunks of consecutive frames. A worker renders a chunk as one
process would render ``--frames A:B``: it builds the scene's world and simulates it from frame 0,
rendering only the chunk's frames, so every frame is the single-process run's frame bit for bit
(a run is deterministic across ``--frames`` chunks and thread counts: tests/test_determinism.py).
Simulating again from frame 0 costs the animation of the frames before the chunk (milliseconds
a frame, against the hundreds a frame that make a run worth distributing); shipping the simulated
state would cost a copy of every table per chunk and state the World does not serialise (see the
measurements in benchmarks/RESULTS.md, "Distributed rendering").

Each worker reads the scene and loads its models once (cached per worker process, keyed by the
scene text); the client ships the scene file's text, so a worker needs only the model files: at the
same paths (a shared file system, or the same checkout), or under its ``--assets`` root. With
``ship_assets`` (``--ship-assets``) the client sends instead the bytes of every file reading the
scene opened (recorded through Python's ``open`` audit event: model files, glTF buffers and
textures, MD5 animations, plugins, height maps), once to each worker, which writes them under a
folder of its own at the same absolute paths.

Output: a PNG folder gets each chunk's frames, renamed to their place in the run; an MP4 is
written as one file per chunk (each starting on a key frame: its own encoder) joined by ffmpeg's
concat demuxer without re-encoding. Everything goes to a temporary beside the output, moved into
place only when every chunk is done: a failed run leaves no output.

Faults: a chunk whose worker dies is rescheduled by Dask on another (or the restarted) worker;
finished chunks are kept. A chunk that fails on every try (``retries`` + 1) ends the run with
an error naming its frames.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .errors import ApiError

__all__ = ["run_distributed", "render_chunk", "format_report", "ship", "files_read"]

#: A chunk is at most this many frames (re-simulation grows with a chunk's first frame; small
#: chunks balance the workers).
MAX_CHUNK = 60
_SCENES = {}  # per worker process: key -> (scene, seconds to read it)


def _scene_on_worker(text: str, path: str, assets, shipped=None):
    """The scene (read once per worker process) and the seconds reading it took now (0 when cached).
    With ``shipped`` (:func:`ship`), the files are the shipped copies, under a folder of this worker."""
    from .scene import read_scene

    key = (hashlib.sha256(text.encode()).hexdigest(), path, assets, shipped["key"] if shipped else None)
    hit = _SCENES.get(key)
    if hit is not None:
        return hit[0], 0.0
    t0 = time.perf_counter()
    p = Path(path)
    if shipped is not None:
        root = _unpack(shipped)
        scene = read_scene(_mirrored(root, p), assets=_mirrored(root, shipped["root"]) if shipped["root"] else None)
    else:
        try:
            same = p.is_file() and p.read_text(encoding="utf-8", errors="replace") == text
        except OSError:
            same = False
        if same:
            scene = read_scene(p, assets=assets)
        else:  # the shipped text, its relative model paths under the assets root or the scene's own folder
            folder = Path(tempfile.mkdtemp(prefix="oslecs-scene-"))
            copy = folder / p.name
            copy.write_text(text, encoding="utf-8")
            scene = read_scene(copy, assets=assets or str(p.parent))
    seconds = time.perf_counter() - t0
    _SCENES[key] = (scene, seconds)
    return scene, seconds


# -- shipping the files a scene reads (workers without a shared file system) --------------------
_RECORDING = []  # a stack of lists the audit hook appends opened paths to
_HOOKED = False
_MIRRORS = {}  # per worker process: payload key -> the folder its files were written under


def _audit(event, args):
    if event == "open" and _RECORDING and isinstance(args[0], (str, bytes, os.PathLike)):
        mode = args[1]
        if mode is None or "r" in str(mode):
            _RECORDING[-1].append(os.fsdecode(args[0]))


def files_read(fn, *args, **kwargs) -> tuple:
    """``(fn(*args, **kwargs), files)``: the result and the data files it opened for reading
    (Python's ``open`` audit event), less Python's own (the interpreter, packages, oslecs, caches)."""
    global _HOOKED
    from . import lod

    if not _HOOKED:
        sys.addaudithook(_audit)
        _HOOKED = True
    _RECORDING.append([])
    try:
        result = fn(*args, **kwargs)
    finally:
        opened = _RECORDING.pop()
    skip = [Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve(), Path(__file__).resolve().parent,
            Path(__file__).resolve().parents[1] / "systems", lod.cache_dir().resolve()]
    files = []
    for name in dict.fromkeys(opened):
        f = Path(name).resolve()
        if not f.is_file() or f.suffix in (".py", ".pyc") and "site-packages" in f.parts:
            continue
        if any(f == s or s in f.parents for s in skip):
            continue
        files.append(f)
    return result, files


def ship(scene, assets=None) -> dict:
    """The bytes of every file reading ``scene`` opens (the scene file, models, their buffers and
    textures, effect plugins, height maps), for workers that cannot see them: read again, recorded."""
    from .scene import default_asset_roots, read_scene

    _, files = files_read(read_scene, scene.path, assets=assets)
    # and whatever the scene resolved, recorded or not (a file opened outside Python's open is not)
    named = [Path(scene.path)] + [Path(p) for p in scene.model_paths.values() if not str(p).startswith("procedural:")]
    named += [Path(m["texture"]) for m in scene.data["models"].values() if m.get("texture")]
    for f in named:
        f = f.resolve()
        if f.is_file() and f not in files:
            files.append(f)
    payload = {str(f): f.read_bytes() for f in files}
    digest = hashlib.sha256()
    for name in sorted(payload):
        digest.update(name.encode() + b"\0" + payload[name])
    roots = [r.resolve() for r in default_asset_roots(assets) if r.is_dir()]
    used = next((r for r in roots if any(r in Path(f).parents for f in payload)), None)
    return {"key": digest.hexdigest(), "files": payload, "root": str(used) if used else None,
            "bytes": sum(len(b) for b in payload.values())}


def _mirrored(root: Path, path) -> Path:
    return root / Path(path).resolve().relative_to(Path(path).resolve().anchor)


def _unpack(shipped) -> Path:
    """Write the shipped files under a folder of this worker process (once per payload)."""
    root = _MIRRORS.get(shipped["key"])
    if root is None:
        root = Path(tempfile.mkdtemp(prefix="oslecs-shipped-"))
        for name, data in shipped["files"].items():
            target = _mirrored(root, name)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        _MIRRORS[shipped["key"]] = root
    return root


def _warm(text: str, path: str, assets, resolution, shipped=None) -> float:
    """On a worker: read the scene, load its models and the kernels and renderer it uses, by
    rendering its first frame (to a temporary); returns the seconds it took."""
    import numba

    from .runner import run_scene

    if os.environ.get("LP_NUM_THREADS") == "1":  # a LocalCluster's worker: one thread of kernels too
        numba.set_num_threads(1)
    t0 = time.perf_counter()
    scene, _ = _scene_on_worker(text, path, assets, shipped)
    with tempfile.TemporaryDirectory(prefix="oslecs-warm-") as tmp:
        run_scene(scene, out=Path(tmp) / "frame", frames=(0, 1), resolution=resolution, quiet=True)
    return time.perf_counter() - t0


class _Progress:
    """Frames of a chunk written so far, sent to the client as worker events (at most 10 a second)."""

    def __init__(self, topic, start):
        self.topic, self.start, self.done, self.sent = topic, start, 0, 0.0

    def _send(self):
        try:
            from dask.distributed import get_worker

            get_worker().log_event(self.topic, (self.start, self.done))
        except (ImportError, ValueError):  # not on a worker
            pass

    def update(self, n=1):
        self.done += n
        if time.perf_counter() - self.sent > 0.1:
            self.sent = time.perf_counter()
            self._send()

    def close(self):
        self._send()


def render_chunk(text: str, path: str, assets, start: int, stop: int, resolution, kind: str, folder: str,
                 shipped=None, topic=None) -> dict:
    """On a worker: frames ``start:stop`` of the scene (``text`` of the file at ``path``) into
    ``folder`` (``chunk_START`` PNG folder or ``chunk_START.mp4``); returns its timings."""
    from .runner import run_scene

    t0 = time.perf_counter()
    scene, load_s = _scene_on_worker(text, path, assets, shipped)
    out = Path(folder) / (f"chunk_{start:06d}" + (".mp4" if kind == "mp4" else ""))
    summary = run_scene(scene, out=out, frames=(start, stop), resolution=resolution, quiet=True,
                        progress=_Progress(topic, start) if topic else None)
    wall = time.perf_counter() - t0
    n = stop - start
    rendered = n * (summary["animation"] + summary["rendering"] + summary["encoding"]) / 1e3
    try:
        from dask.distributed import get_worker

        worker = get_worker().name
    except (ImportError, ValueError):
        worker = os.getpid()
    return {"start": start, "stop": stop, "worker": str(worker), "pid": os.getpid(), "seconds": wall,
            "models": {name: str(p) for name, p in scene.model_paths.items()},
            "load_s": load_s, "build_s": summary["build_ms"] / 1e3,
            "resimulation_s": max(wall - load_s - summary["build_ms"] / 1e3 - rendered, 0.0),
            "frame_ms": {k: summary[k] for k in ("animation", "rendering", "encoding")}}


def chunks(start: int, stop: int, workers: int, chunk_frames: int | None = None) -> list:
    """``[(a, b), ...]``: the frame range in chunks of ``chunk_frames`` (default: about four per
    worker, at most :data:`MAX_CHUNK`)."""
    total = stop - start
    if chunk_frames is None:
        chunk_frames = min(MAX_CHUNK, max(1, math.ceil(total / (4 * max(1, workers)))))
    if isinstance(chunk_frames, bool) or not isinstance(chunk_frames, int) or chunk_frames < 1:
        raise ApiError(f"chunk_frames: expected a whole number of frames >= 1, got {chunk_frames!r}")
    return [(a, min(a + chunk_frames, stop)) for a in range(start, stop, chunk_frames)]


def _client(workers, scheduler):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ApiError("distributed rendering needs Dask: pip install \"oslecs[distributed]\"") from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as e:
            raise ApiError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: {e}") from None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ApiError(f"workers: expected a whole number of worker processes >= 1, got {workers!r}")
    # one thread a worker, and its kernels and rasteriser on one thread: workers share the cores
    env = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}  # numba's: render_chunk (set before its threads start)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           env=env, silence_logs=40)
    return Client(cluster), cluster


def run_distributed(scene, *, out=None, frames=None, resolution=None, workers: int | None = None,
                    scheduler: str | None = None, chunk_frames: int | None = None, assets=None, retries: int = 2,
                    ship_assets: bool = False, quiet: bool = False) -> dict:
    """Render ``scene`` (a read :class:`oslecs.scene.Scene`) on a LocalCluster of ``workers``
    single-threaded processes, or on the Dask cluster at ``scheduler``; the same output as
    :func:`oslecs.runner.run_scene`. ``ship_assets``: send the workers the bytes of every file the
    scene reads (:func:`ship`) instead of their paths, for workers without a shared file system.
    Returns a report: frames, chunks, seconds, frames per second, and per worker and per chunk the
    time, asset loading, build and re-simulation."""
    from .runner import check_output, frame_range, output_size_estimate
    from .scene_schema import output_problems
    from .video import _remove, move_into_place, partial_path, remove_stale_partials

    data = scene.data
    o = data["output"]
    width, height = resolution or (int(o["resolution"][0]), int(o["resolution"][1]))
    fps = float(o["fps"])
    rng = frame_range(scene, frames)
    path = Path(out or o["path"])
    found = output_problems(path, (width, height), fps, (rng.start, rng.stop),
                            ("--out" if out else "output.path", "--resolution" if resolution else "output.resolution",
                             "--frames" if frames else "output.frames"))
    if found:
        raise ApiError("; ".join(f"{key}: {message}" for key, message in found))
    suffix = path.suffix.lower()
    kind = {"": "png", ".mp4": "mp4", ".m4v": "mp4"}.get(suffix)
    if kind is None:
        raise ApiError(f"{path}: a distributed run writes MP4 or a folder of PNG frames, not {suffix!r} "
                       "(render to a folder, then convert)")
    check_output(path, estimate=output_size_estimate(path, width, height, len(rng)))
    text = Path(scene.path).read_text(encoding="utf-8", errors="replace")
    remove_stale_partials(path.parent)
    temp = partial_path(path, ".chunks")
    temp.mkdir()
    t0 = time.perf_counter()
    client, cluster = None, None
    try:
        client, cluster = _client(workers, scheduler)
        n_workers = len(client.scheduler_info()["workers"]) or 1
        t_start = time.perf_counter()
        shipped = None
        if ship_assets:
            payload = ship(scene, assets)
            shipped = client.scatter(payload, broadcast=True)  # once per worker; a restarted one fetches it
            shipped_bytes = payload["bytes"]
        # every worker loads the models and the compiled kernels once, before any chunk
        if not quiet:
            print(f"oslecs: {n_workers} worker(s) loading the scene's models and kernels (once each)...",
                  file=sys.stderr, flush=True)
        warm = [client.submit(_warm, text, str(scene.path), assets, (width, height), shipped, workers=[address],
                              allow_other_workers=False, pure=False, key=f"oslecs-warm-{address}-{os.getpid()}")
                for address in client.scheduler_info()["workers"]]
        started = dict(zip(client.scheduler_info()["workers"], client.gather(warm)))
        start_s = time.perf_counter() - t_start
        parts = chunks(rng.start, rng.stop, n_workers, chunk_frames)
        report = _render(client, parts, text, scene, assets, (width, height), kind, temp, retries, quiet, len(rng),
                         shipped)
        report["shipped_bytes"] = shipped_bytes if ship_assets else 0
        final = partial_path(path, suffix)
        if kind == "png":
            final.mkdir()
            for a, _ in parts:
                for f in sorted((temp / f"chunk_{a:06d}").glob("frame_*.png")):
                    k = int(f.stem.split("_")[1]) + a - rng.start
                    os.replace(f, final / f"frame_{k:05d}.png")
        else:
            _concat([temp / f"chunk_{a:06d}.mp4" for a, _ in parts], final)
        move_into_place(final, path)
    except BaseException:
        for leftover in path.parent.glob(f".{path.name}.partial-{os.getpid()}-*"):
            _remove(leftover)
        raise
    finally:
        _remove(temp)
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    report.update(output=str(path), seconds=time.perf_counter() - t0, worker_start_s=start_s,
                  worker_warm_s=max(started.values()), scheduler=scheduler or f"LocalCluster({n_workers} workers)")
    report["frames_per_second"] = len(rng) / report["seconds"]
    return report


def _render(client, parts, text, scene, assets, size, kind, temp, retries, quiet, total, shipped=None) -> dict:
    from dask.distributed import as_completed

    import uuid

    topic = f"oslecs-progress-{uuid.uuid4().hex}"
    bar = None
    if not quiet:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="frame", file=sys.stderr, dynamic_ncols=True, leave=True)
        written = {}  # chunk -> frames written (the most any try reported: a retried chunk counts once)

        def on_progress(event):
            start, n = event[1]
            written[start] = max(written.get(start, 0), n)
            bar.n = min(sum(written.values()), total)
            bar.refresh()

        client.subscribe_topic(topic, on_progress)
    futures = {client.submit(render_chunk, text, str(scene.path), assets, a, b, size, kind, str(temp), shipped,
                             None if quiet else topic, key=f"oslecs-chunk-{a}-{b}-{os.getpid()}-{id(parts)}",
                             retries=retries, pure=False): (a, b)
               for a, b in parts}
    done = []
    try:
        for future in as_completed(futures):
            a, b = futures[future]
            try:
                done.append(future.result())
            except Exception as e:
                for other in futures:
                    other.cancel()
                raise ApiError(f"frames {a}:{b} failed on every try ({retries + 1}): {type(e).__name__}: {e}") from e
            if bar is not None:
                written[a] = b - a
                bar.n = min(sum(written.values()), total)
                bar.refresh()
    finally:
        if bar is not None:
            client.unsubscribe_topic(topic)
            bar.close()
    done.sort(key=lambda r: r["start"])
    per_worker = {}
    for r in done:
        w = per_worker.setdefault(r["worker"], {"chunks": 0, "frames": 0, "seconds": 0.0})
        w["chunks"] += 1
        w["frames"] += r["stop"] - r["start"]
        w["seconds"] += r["seconds"]
    return {"frames": total, "chunks": done, "workers": per_worker}


def _concat(files: list, out: Path) -> None:
    """Join MP4 files of one encoding into ``out`` without re-encoding (ffmpeg's concat demuxer)."""
    import imageio_ffmpeg

    listing = out.parent / f"{out.name}.txt"
    listing.write_text("".join(f"file '{f.resolve()}'\n" for f in files))
    try:
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-nostdin", "-loglevel", "error", "-f", "concat", "-safe",
               "0", "-i", str(listing), "-c", "copy", "-f", "mp4", str(out)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise OSError(f"{out}: ffmpeg could not join the chunks: {done.stderr.strip()}")
    finally:
        listing.unlink(missing_ok=True)


def format_report(report: dict) -> str:
    """The end-of-run summary: output, throughput, each worker's share and the overheads."""
    chunks_ = report["chunks"]
    lines = [f"wrote {report['output']}: {report['frames']} frames in {report['seconds']:.1f} s "
             f"({report['frames_per_second']:.2f} frames/s) on {report['scheduler']}, {len(chunks_)} chunks; "
             f"workers started in {report['worker_warm_s']:.1f} s (models and kernels loaded once each)"]
    for name, w in sorted(report["workers"].items()):
        lines.append(f"  worker {name}: {w['chunks']} chunks, {w['frames']} frames, {w['seconds']:.1f} s")
    if chunks_:
        resim = sum(c["resimulation_s"] for c in chunks_) / len(chunks_)
        build = sum(c["build_s"] for c in chunks_) / len(chunks_)
        lines.append(f"  per chunk: build {build * 1e3:.0f} ms, re-simulation to its first frame "
                     f"{resim * 1e3:.0f} ms on average")
    return "\n".join(lines)

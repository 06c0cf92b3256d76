"""Frame writers (H.264 MP4, PNG sequence, GIF) that only ever leave complete output behind.

Every writer works on a temporary beside its output (``.NAME.partial-PID-XXXXXXXX``) and moves it
into place in :meth:`FrameWriter.close`; leaving a ``with`` block by an exception (KeyboardInterrupt
included, and the CLI turns SIGTERM and SIGHUP into one) or calling :meth:`FrameWriter.abort`
removes the temporary, and whatever was at the output path before stays untouched. A temporary
left by a process that was killed outright (SIGKILL, power loss) is recognised by the process id
in its name and removed by the next writer opened in that folder. The ffmpeg encoder runs in its
own process group (a Ctrl-C in the terminal reaches only oslecs, which ends it) and, on Linux,
is killed by the kernel if the thread that started it dies. Frames are ``(height, width, 3) uint8`` RGB arrays, row 0 at
the top, all of one size; :func:`open_writer` picks a writer by the output's extension.

No GL here: frames usually come from :class:`oslecs.render.Renderer`.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import sys
import threading
import uuid
from pathlib import Path

import numpy as np

from .errors import ApiError

__all__ = ["FrameWriter", "Mp4Writer", "PngSequenceWriter", "GifWriter", "open_writer", "partial_path",
           "remove_stale_partials"]

_log = logging.getLogger(__name__)
# .NAME.partial-PID-XXXXXXXX[.ext] (a writer's temporary), .NAME.old-PID-XXXXXXXX (a replaced PNG folder)
_TEMPORARY = re.compile(r"^\..+\.(?:partial|old)-(\d+)-[0-9a-f]{8}(?:\.[A-Za-z0-9]+)?$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # someone else's process (or not a pid we can ask about): leave its files alone
    return True


def remove_stale_partials(folder: str | os.PathLike) -> list:
    """Remove the temporaries that writers of processes no longer running left in ``folder``
    (killed before they could clean up); returns the paths removed."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _TEMPORARY.match(entry.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            try:
                _remove(entry)
            except OSError:
                continue
            _log.info("removed %s, left by a run that was killed", entry)
            removed.append(entry)
    return removed


class FrameWriter:
    """Base of the writers: validation, the temporary and the final move.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (or folder, for a PNG sequence); its parent folder must exist.
    fps : float
        Frames per second, > 0.
    size : (width, height), optional
        Expected frame size; by default the first frame's.
    """

    suffix = ""
    is_folder = False

    def __init__(self, path, *, fps: float = 30.0, size=None):
        self.path = Path(os.fspath(path))
        try:
            self.fps = float(fps)
        except (TypeError, ValueError):
            raise ApiError(f"fps: expected a number of frames per second, got {fps!r}") from None
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ApiError(f"fps: expected a positive number of frames per second, got {fps!r}")
        if not self.path.parent.is_dir():
            raise ApiError(f"{self.path}: the folder {self.path.parent} does not exist")
        if self.path.exists() and self.path.is_dir() != self.is_folder:
            kind = "a folder" if self.path.is_dir() else "a file"
            raise ApiError(f"{self.path}: is {kind}; a {type(self).__name__} writes "
                           f"{'a folder of PNG files' if self.is_folder else 'one file'} there")
        self._shape = None
        if size is not None:
            w, h = (int(x) for x in size)
            if w < 1 or h < 1:
                raise ApiError(f"size: expected a positive (width, height), got {size!r}")
            self._check_size(w, h)
            self._shape = (h, w, 3)
        self.frames_written = 0
        remove_stale_partials(self.path.parent)
        self._temp = partial_path(self.path, self.suffix)
        self._open = False
        self._done = False

    # -- the interface -----------------------------------------------------------------------
    def write(self, frame) -> None:
        """Append one ``(height, width, 3) uint8`` frame."""
        if self._done:
            raise ApiError(f"{self.path}: the writer is closed")
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ApiError(f"{self.path}: frame {self.frames_written}: expected a (height, width, 3) uint8 RGB array, "
                           f"got shape {frame.shape} and dtype {frame.dtype}")
        if self._shape is None:
            self._check_size(frame.shape[1], frame.shape[0])
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ApiError(f"{self.path}: frame {self.frames_written} is {frame.shape[1]}x{frame.shape[0]}, "
                           f"the video is {self._shape[1]}x{self._shape[0]}: every frame must have one size")
        if not self._open:
            self._start()
            self._open = True
        self._write(np.ascontiguousarray(frame))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the output and move it into place (replacing what was there); idempotent."""
        if self._done:
            return
        if self.frames_written == 0:
            self.abort()
            raise ApiError(f"{self.path}: no frames were written; nothing was saved")
        try:
            self._finish()
        except BaseException:
            self.abort()
            raise
        self._done = True
        self._move_into_place()

    def abort(self) -> None:
        """Stop and remove the temporary; the output path keeps what it had."""
        if self._done:
            return
        self._done = True
        try:
            if self._open:
                self._cancel()
        finally:
            _remove(self._temp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def __del__(self):
        try:
            self.abort()
        except Exception:
            pass

    # -- for subclasses ----------------------------------------------------------------------
    def _check_size(self, width: int, height: int) -> None:
        pass

    def _start(self) -> None:
        raise NotImplementedError

    def _write(self, frame: np.ndarray) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    def _cancel(self) -> None:
        self._finish()

    def _move_into_place(self) -> None:
        move_into_place(self._temp, self.path)


def move_into_place(temp: Path, path: Path) -> None:
    """Replace ``path`` by the finished temporary ``temp`` (a file, or a folder replacing a folder)."""
    if Path(temp).is_dir() and Path(path).is_dir():
        old = Path(path).parent / f".{Path(path).name}.old-{_tag()}"
        os.replace(path, old)
        os.replace(temp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(temp, path)


def _tag() -> str:
    return f"{os.getpid()}-{uuid.uuid4().hex[:8]}"


def partial_path(path: str | os.PathLike, suffix: str = "") -> Path:
    """The temporary an output at ``path`` is written to before it is moved into place
    (``.NAME.partial-PID-XXXXXXXX``; :func:`remove_stale_partials` knows it)."""
    path = Path(path)
    return path.parent / f".{path.name}.partial-{_tag()}{suffix}"


def _die_with_parent():
    """A ``preexec_fn`` that has the kernel kill the child when the thread that forked it dies
    (Linux's PR_SET_PDEATHSIG), or None where that does not exist. Prepared in the parent: the
    child only makes the one system call."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return None  # a worker thread may end before the encoder should
    try:
        import ctypes
        import signal

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    kill = int(signal.SIGKILL)

    def preexec():
        prctl(1, kill, 0, 0, 0)  # PR_SET_PDEATHSIG

    return preexec


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()


class Mp4Writer(FrameWriter):
    """H.264 (libx264, yuv420p) MP4, piped to the ffmpeg that imageio-ffmpeg ships.

    Frames are never resized (no macro-block padding); yuv420p needs an even width and height,
    so odd sizes are an error. ``crf`` is x264's constant rate factor (0 lossless .. 51 worst).
    """

    suffix = ".mp4"

    def __init__(self, path, *, fps: float = 30.0, size=None, crf: int = 18, preset: str = "veryfast"):
        if not 0 <= int(crf) <= 51:
            raise ApiError(f"crf: expected 0..51, got {crf!r}")
        self.crf, self.preset = int(crf), str(preset)
        self._proc = None
        self._log = None
        super().__init__(path, fps=fps, size=size)

    def _check_size(self, width, height):
        if width % 2 or height % 2:
            raise ApiError(f"{self.path}: H.264 (yuv420p) needs an even width and height, got {width}x{height}; "
                           f"render at {width + width % 2}x{height + height % 2} (or crop), or write PNG/GIF")

    def _start(self):
        import subprocess
        import tempfile

        import imageio_ffmpeg

        h, w = self._shape[:2]
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-nostdin", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", repr(self.fps), "-i", "-",
               "-an", "-c:v", "libx264", "-preset", self.preset, "-crf", str(self.crf), "-pix_fmt", "yuv420p",
               "-f", "mp4", str(self._temp)]
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                      process_group=0, preexec_fn=_die_with_parent())

    def _write(self, frame):
        try:
            self._proc.stdin.write(frame.data)
        except BrokenPipeError:
            raise OSError(f"{self.path}: ffmpeg stopped: {self._stderr()}") from None

    def _stderr(self) -> str:
        self._proc.wait()
        self._log.seek(0)
        return self._log.read().decode(errors="replace").strip()

    def _finish(self):
        proc = self._proc
        try:
            proc.stdin.close()
            if proc.wait() != 0:
                raise OSError(f"{self.path}: ffmpeg failed (exit {proc.returncode}): {self._stderr()}")
        finally:
            self._log.close()

    def _cancel(self):
        proc = self._proc
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stdin.close()
        self._log.close()


class PngSequenceWriter(FrameWriter):
    """A folder of ``frame_00000.png``, ``frame_00001.png``, ... (``compress_level`` 0..9, zlib)."""

    is_folder = True

    def __init__(self, path, *, fps: float = 30.0, size=None, compress_level: int = 1):
        if int(compress_level) not in range(10):
            raise ApiError(f"compress_level: expected 0..9, got {compress_level!r}")
        self.compress_level = int(compress_level)
        super().__init__(path, fps=fps, size=size)

    def _start(self):
        self._temp.mkdir()

    def _write(self, frame):
        from PIL import Image

        Image.fromarray(frame).save(self._temp / f"frame_{self.frames_written:05d}.png",
                                    compress_level=self.compress_level)

    def _finish(self):
        pass

    def _cancel(self):
        pass


class GifWriter(FrameWriter):
    """An animated, looping GIF (frames are kept in memory and encoded by Pillow on close)."""

    suffix = ".gif"

    def __init__(self, path, *, fps: float = 15.0, size=None, loop: int = 0):
        self.loop = int(loop)
        self._frames = []
        super().__init__(path, fps=fps, size=size)

    def _start(self):
        self._frames = []

    def _write(self, frame):
        self._frames.append(frame.copy())

    def _finish(self):
        from PIL import Image

        images = [Image.fromarray(f) for f in self._frames]
        images[0].save(self._temp, format="GIF", save_all=True, append_images=images[1:],
                       duration=round(1000.0 / self.fps), loop=self.loop, optimize=False)
        self._frames = []

    def _cancel(self):
        self._frames = []


_WRITERS = {".mp4": Mp4Writer, ".m4v": Mp4Writer, ".gif": GifWriter, "": PngSequenceWriter}
#: Output extensions :func:`open_writer` accepts ("" is a folder of PNG frames).
WRITER_EXTENSIONS = tuple(_WRITERS)


def open_writer(path: str | os.PathLike, *, fps: float = 30.0, **options) -> FrameWriter:
    """The writer for ``path`` by extension: ``.mp4`` (H.264), ``.gif``, or no extension (a PNG folder)."""
    suffix = Path(os.fspath(path)).suffix.lower()
    kind = _WRITERS.get(suffix)
    if kind is None:
        raise ApiError(f"{path}: unknown video extension {suffix!r}; use .mp4, .gif or a folder name (PNG frames)")
    return kind(path, fps=fps, **options)

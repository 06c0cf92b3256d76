"""A real ``oslecs run`` stopped by a signal leaves nothing behind: no output, no temporary, no encoder.

SIGINT, SIGTERM and SIGHUP end the run cleanly (exit 128 + the signal's number); a run killed
outright (SIGKILL) takes its ffmpeg child with it, and the next writer in that folder removes
the temporary it left.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from oslecs.video import open_writer

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc: Linux")

SCENE = """
[models.p]
path = "procedural:humanoid"
[[crowd]]
model = "p"
count = 4
clip = "walk"
[output]
resolution = [96, 64]
duration = 600
"""


def encoders(folder: Path) -> list:
    """Pids of the processes (ffmpeg) whose command line names a file in ``folder``."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if str(folder) in cmd and "ffmpeg" in cmd:
                out.append(int(entry.name))
    return out


def start(tmp_path, out: str):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    proc = subprocess.Popen([sys.executable, "-m", "oslecs", "run", str(scene), "--out", str(tmp_path / out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240  # a cold numba cache compiles first
    while not any(".partial-" in p.name for p in tmp_path.iterdir()):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the run did not start writing: {proc.communicate()}")
        time.sleep(0.05)
    time.sleep(0.5)  # some frames into the run
    return proc


def leftovers(tmp_path) -> list:
    return sorted(p.name for p in tmp_path.iterdir() if p.name != "scene.toml")


@pytest.mark.parametrize("sig, out", [(signal.SIGINT, "out.mp4"), (signal.SIGTERM, "out.mp4"),
                                      (signal.SIGHUP, "out.mp4"), (signal.SIGTERM, "frames")])
def test_a_signal_ends_the_run_and_leaves_nothing(tmp_path, sig, out):
    proc = start(tmp_path, out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert f"interrupted ({signal.Signals(sig).name}); nothing written" in err
    assert "Traceback" not in err
    assert leftovers(tmp_path) == []
    assert encoders(tmp_path) == []


def test_sigkill_takes_the_encoder_and_the_next_run_removes_the_partial(tmp_path):
    proc = start(tmp_path, "out.mp4")
    assert encoders(tmp_path)
    proc.kill()
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 10
    while encoders(tmp_path) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert encoders(tmp_path) == []  # the kernel ended it with its parent (PR_SET_PDEATHSIG)
    left = leftovers(tmp_path)
    assert len(left) == 1 and left[0].startswith(".out.mp4.partial-")
    mine = tmp_path / f".mine.mp4.partial-{os.getpid()}-0123abcd.mp4"  # a live process's: kept
    mine.write_bytes(b"")
    with open_writer(tmp_path / "next.gif", fps=10) as w:
        w.write(np.zeros((16, 16, 3), np.uint8))
    assert leftovers(tmp_path) == [mine.name, "next.gif"]


def test_during_a_run_a_signal_is_noted_and_raised_at_the_next_check():
    from oslecs import interrupts

    reached, before = False, signal.getsignal(signal.SIGTERM)
    with pytest.raises(interrupts.Interrupted) as e:
        with interrupts.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run by now, and raised nothing here
            reached = True
            interrupts.check()
    assert reached and e.value.signum == signal.SIGTERM and interrupts.pending() is None
    assert signal.getsignal(signal.SIGTERM) is before  # the previous handler is back


def test_a_signal_a_library_wrapped_in_its_own_exception_still_reads_as_the_signal():
    from oslecs import interrupts

    with pytest.raises(interrupts.Interrupted) as e:
        with interrupts.install():
            try:
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(0.05)
            except KeyboardInterrupt as k:  # as ctypes does: ArgumentError from the KeyboardInterrupt
                raise ValueError("wrapped") from k
    assert e.value.signum == signal.SIGHUP and isinstance(e.value.__cause__, ValueError)
    assert interrupts.pending() is None

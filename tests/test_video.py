"""oslecs.video: MP4 / PNG / GIF round trips, atomic output, size and dtype checks."""

import numpy as np
import pytest

from oslecs import ApiError
from oslecs.video import GifWriter, Mp4Writer, PngSequenceWriter, open_writer

W, H = 64, 48


def frames(n=8):
    """Frames with a bright square moving right on a grey ramp."""
    out = []
    for i in range(n):
        f = np.full((H, W, 3), 40, np.uint8)
        f[:, :, 2] = np.linspace(0, 200, W).astype(np.uint8)
        f[16:32, 4 + 6 * i: 20 + 6 * i] = (250, 250, 40)
        out.append(f)
    return out


def square_x(frame):
    yellow = (frame[:, :, 0] > 180) & (frame[:, :, 1] > 180) & (frame[:, :, 2] < 120)
    return np.flatnonzero(yellow.any(axis=0)).mean()


def read_mp4(path):
    """Decode with the bundled ffmpeg: ((width, height), fps, frames)."""
    import re
    import subprocess

    import imageio_ffmpeg

    done = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-i", str(path), "-f", "rawvideo",
                           "-pix_fmt", "rgb24", "-"], capture_output=True, check=True)
    info = re.search(r"Video: h264.*?, (\d+)x(\d+).*?, ([\d.]+) fps", done.stderr.decode())
    assert info, done.stderr.decode()
    w, h, fps = int(info[1]), int(info[2]), float(info[3])
    data = np.frombuffer(done.stdout, np.uint8)
    assert data.size % (w * h * 3) == 0
    return (w, h), fps, list(data.reshape(-1, h, w, 3))


def test_mp4_round_trip(tmp_path):
    path = tmp_path / "out.mp4"
    src = frames()
    with Mp4Writer(path, fps=24) as writer:
        for f in src:
            writer.write(f)
        assert not path.exists()  # only the temporary while writing
    size, fps, back = read_mp4(path)
    assert size == (W, H) and fps == 24
    assert len(back) == len(src)
    for a, b in zip(src, back):
        assert np.abs(a.astype(int) - b.astype(int)).mean() < 8
    xs = [square_x(f) for f in back]
    assert np.all(np.diff(xs) > 4)
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]


def test_png_sequence_round_trip(tmp_path):
    import imageio.v3 as iio

    path = tmp_path / "frames"
    src = frames(5)
    with open_writer(path) as writer:
        assert isinstance(writer, PngSequenceWriter)
        for f in src:
            writer.write(f)
    names = sorted(p.name for p in path.iterdir())
    assert names == [f"frame_{i:05d}.png" for i in range(5)]
    for i, f in enumerate(src):
        np.testing.assert_array_equal(iio.imread(path / names[i]), f)
    with open_writer(path) as writer:  # replacing an existing sequence
        writer.write(src[0])
    assert sorted(p.name for p in path.iterdir()) == ["frame_00000.png"]
    assert [p.name for p in tmp_path.iterdir()] == ["frames"]


def test_gif_round_trip(tmp_path):
    import imageio.v3 as iio

    path = tmp_path / "anim.gif"
    src = frames(6)
    with open_writer(path, fps=10) as writer:
        assert isinstance(writer, GifWriter)
        for f in src:
            writer.write(f)
    back = iio.imread(path, index=None)
    assert back.shape[:3] == (6, H, W)
    xs = [square_x(f[:, :, :3]) for f in back]
    assert np.all(np.diff(xs) > 4)


@pytest.mark.parametrize("name", ["out.mp4", "anim.gif", "frames"])
@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_an_exception_inside_the_writer_leaves_no_output(tmp_path, name, error):
    path = tmp_path / name
    with pytest.raises(error):
        with open_writer(path) as writer:
            for f in frames(3):
                writer.write(f)
            raise error("stop")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_leaves_an_existing_output_untouched(tmp_path):
    path = tmp_path / "out.mp4"
    path.write_bytes(b"previous video")
    with pytest.raises(ApiError, match="one size"):
        with Mp4Writer(path) as writer:
            writer.write(frames(1)[0])
            writer.write(np.zeros((H, W + 2, 3), np.uint8))
    assert path.read_bytes() == b"previous video"
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]


def test_odd_sizes_are_a_clear_error_for_h264(tmp_path):
    with pytest.raises(ApiError, match="even width and height.*65x48"):
        with Mp4Writer(tmp_path / "odd.mp4") as writer:
            writer.write(np.zeros((48, 65, 3), np.uint8))
    with pytest.raises(ApiError, match="even"):
        Mp4Writer(tmp_path / "odd.mp4", size=(64, 47))
    assert list(tmp_path.iterdir()) == []
    with open_writer(tmp_path / "odd.gif") as writer:  # other formats take any size
        writer.write(np.zeros((47, 65, 3), np.uint8))


@pytest.mark.parametrize("bad, match", [
    (np.zeros((H, W, 3), np.float32), "uint8"),
    (np.zeros((H, W), np.uint8), r"\(height, width, 3\)"),
    (np.zeros((H, W, 4), np.uint8), r"\(height, width, 3\)"),
])
def test_frame_dtype_and_shape_are_checked(tmp_path, bad, match):
    writer = PngSequenceWriter(tmp_path / "f")
    with pytest.raises(ApiError, match=match):
        writer.write(bad)
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_writer_argument_errors(tmp_path):
    with pytest.raises(ApiError, match="unknown video extension"):
        open_writer(tmp_path / "x.avi")
    with pytest.raises(ApiError, match="fps"):
        Mp4Writer(tmp_path / "x.mp4", fps=0)
    with pytest.raises(ApiError, match="does not exist"):
        Mp4Writer(tmp_path / "missing" / "x.mp4")
    (tmp_path / "folder.mp4").mkdir()
    with pytest.raises(ApiError, match="is a folder"):
        Mp4Writer(tmp_path / "folder.mp4")
    with pytest.raises(ApiError, match="no frames"):
        with Mp4Writer(tmp_path / "empty.mp4"):
            pass
    assert not (tmp_path / "empty.mp4").exists()
    writer = GifWriter(tmp_path / "a.gif")
    writer.write(frames(1)[0])
    writer.close()
    with pytest.raises(ApiError, match="closed"):
        writer.write(frames(1)[0])

"""``oslecs run``: video output, frame ranges, determinism, interruption, exit statuses; every scene validates."""

import textwrap
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from oslecs.cli import main
from tests.shared import ASSETS
from tests.test_video import read_mp4

SCENES = Path(__file__).resolve().parents[1] / "scenes"

SMALL = """
[scene]
seed = 5

[models.person]
path = "procedural:humanoid"

[[crowd]]
model = "person"
count = 4
clip = "walk"
time = {uniform = [0, 1]}
travel = 1.1
placement = {kind = "line", start = [-1.5, 0, 0], end = [1.5, 0, 0]}
tint = {choice = [[1, 0.5, 0.5], [0.5, 1, 0.5]]}

[[crowd.effects]]
kind = "sway"
amplitude = {uniform = [2, 6]}

[[crowd.actions]]
clip = "wave"
fraction = 0.5
at = 0.1
mask = "clip"

[camera]
position = [0, 2.0, 6]
target = [0, 0.9, 0]

[output]
path = "small.mp4"
resolution = [96, 64]
fps = 10
duration = 1.2
"""


def scene(tmp_path, text=SMALL, name="small.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_mp4_has_the_frames_size_and_motion(tmp_path):
    out = tmp_path / "a.mp4"
    assert main(["run", str(scene(tmp_path)), "--out", str(out), "--quiet"]) == 0
    size, fps, frames = read_mp4(out)
    frames = np.stack(frames)
    assert frames.shape == (12, 64, 96, 3) and fps == 10
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5  # the crowd moved


def test_two_runs_give_identical_frames_and_frame_ranges_match(tmp_path):
    path = scene(tmp_path)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for out, extra in ((a, []), (b, []), (c, ["--frames", "5:9"])):
        assert main(["run", str(path), "--out", str(out), "--quiet", *extra]) == 0
    fa = sorted(a.glob("*.png"))
    fb = sorted(b.glob("*.png"))
    fc = sorted(c.glob("*.png"))
    assert len(fa) == len(fb) == 12 and len(fc) == 4
    for x, y in zip(fa, fb):
        np.testing.assert_array_equal(iio.imread(x), iio.imread(y))
    for k, z in enumerate(fc):
        np.testing.assert_array_equal(iio.imread(fa[5 + k]), iio.imread(z))


def test_resolution_override_and_gif(tmp_path):
    out = tmp_path / "a.gif"
    assert main(["run", str(scene(tmp_path)), "--out", str(out), "--resolution", "64x48", "--frames", "0:3",
                 "--quiet"]) == 0
    frames = np.stack(list(iio.imiter(out)))
    assert frames.shape[:3] == (3, 48, 64)


def test_interrupted_run_leaves_no_output(tmp_path, monkeypatch, capsys):
    from oslecs import render

    calls = {"n": 0}
    original = render.Renderer.render

    def interrupt(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self, *args, **kw)

    monkeypatch.setattr(render.Renderer, "render", interrupt)
    out = tmp_path / "never.mp4"
    assert main(["run", str(scene(tmp_path)), "--out", str(out), "--quiet"]) == 130
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "small.toml"]
    assert "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize("bands, near", [("distances = [6.2]\nupdate_every = [1, 3]", 1),
                                         ("update_every = [3]", 3)])
def test_level_of_detail_poses_far_characters_less_often(tmp_path, monkeypatch, bands, near):
    """[level_of_detail]: rates by distance from the camera eye, every frame; the far ones take turns
    (one band: everyone at that rate)."""
    from oslecs import render

    seen = []
    original = render.Renderer.render

    def record(self, world, camera, lights=None, **kw):
        (model,) = world.models
        table = world.table(model)
        eye = np.asarray(camera.position)
        far = np.linalg.norm(table.columns["placement"][: table.count, :3, 3] - eye, axis=1)
        seen.append((far, world.update_rates(model).copy(), table.columns["update_due"][: table.count].copy()))
        return original(self, world, camera, lights, **kw)

    monkeypatch.setattr(render.Renderer, "render", record)
    text = SMALL.replace("count = 4", "count = 8").replace("\n[output]", f"\n[level_of_detail]\n{bands}\n\n[output]")
    assert main(["run", str(scene(tmp_path, text)), "--out", str(tmp_path / "lod"), "--quiet"]) == 0
    held = 0
    for far, rates, due in seen[1:]:
        assert np.array_equal(rates, np.where(far < 6.2, near, 3))
        assert np.all(due[rates == 1] == 1)
        held += int((due == 0).sum())
    assert 0 < held and any((r == 3).any() for _, r, _ in seen) and any((r == near).any() for _, r, _ in seen)


def test_level_of_detail_shares_far_characters_poses(tmp_path, monkeypatch):
    """[level_of_detail] share_step: pose-sharing steps by distance from the camera eye, every frame."""
    from oslecs import render

    seen = []
    original = render.Renderer.render

    def record(self, world, camera, lights=None, **kw):
        (model,) = world.models
        table = world.table(model)
        far = np.linalg.norm(table.columns["placement"][: table.count, :3, 3] - np.asarray(camera.position), axis=1)
        seen.append((far, table.columns["share_step"][: table.count].copy(), world.pose_sharing_counts(model)))
        return original(self, world, camera, lights, **kw)

    monkeypatch.setattr(render.Renderer, "render", record)
    bands = "distances = [6.2]\nshare_step = [0, 0.5]"
    text = SMALL.replace("count = 4", "count = 8").replace("\n[output]", f"\n[level_of_detail]\n{bands}\n\n[output]")
    assert main(["run", str(scene(tmp_path, text)), "--out", str(tmp_path / "lod"), "--quiet"]) == 0
    shared = 0
    for far, steps, (posed, poses) in seen[1:]:
        assert np.array_equal(steps, np.where(far < 6.2, 0.0, 0.5))
        assert posed == 8 and poses >= int((steps == 0).sum())
        shared += posed - poses
    assert shared > 0 and any((s == 0).any() and (s > 0).any() for _, s, _ in seen)


def test_user_errors_exit_2_in_one_line(tmp_path, capsys):
    bad = scene(tmp_path, SMALL.replace('clip = "walk"', 'clip = "wlak"'), name="bad.toml")
    assert main(["run", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "crowd[0].clip: model 'person' has no clip 'wlak'; did you mean \"walk\"?" in err[0]
    assert "(line 11)" in err[0]
    assert main(["run", str(scene(tmp_path)), "--frames", "9:3"]) == 2
    assert "--frames" in capsys.readouterr().err
    assert main(["validate", str(bad)]) == 2
    assert main(["validate", str(scene(tmp_path))]) == 0
    assert "ok: 1 crowd group(s), 4 characters" in capsys.readouterr().out


def test_internal_error_exits_1(tmp_path, monkeypatch, capsys):
    from oslecs import runner

    def boom(*a, **k):
        raise RuntimeError("kaput")

    monkeypatch.setattr(runner, "build", boom)
    assert main(["run", str(scene(tmp_path)), "--quiet"]) == 1
    assert "internal error: RuntimeError: kaput" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scene_validates(path, capsys):
    import tomllib

    models = tomllib.loads(path.read_text()).get("models", {}).values()
    needs_assets = any(not m["path"].startswith("procedural:") or m.get("retarget") for m in models)
    if needs_assets and not ASSETS.is_dir():
        pytest.skip(f"{path.name} uses the shared assets, not found under {ASSETS}")
    assert main(["validate", str(path), "--assets", str(ASSETS)]) == 0, capsys.readouterr().err
    assert "warning" not in capsys.readouterr().err  # a shipped scene's retargets look plausible


def test_progress_bar_and_summary_when_not_quiet(tmp_path, capsys):
    out = tmp_path / "p.gif"
    assert main(["run", str(scene(tmp_path)), "--out", str(out), "--frames", "0:3"]) == 0
    captured = capsys.readouterr()
    assert "3/3" in captured.err  # the progress bar's frames done
    assert "wrote" in captured.out and "animation" in captured.out and "rendering" in captured.out

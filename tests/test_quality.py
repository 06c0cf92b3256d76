"""benchmarks.quality: the image metrics that judge level of detail, on frames whose answers are
known, and on culled frames (which must be perfect)."""

import numpy as np
import pytest

from benchmarks.quality import frame_quality, silhouette, within_budget


def _frame(rects, size=(60, 80), bg=(200, 210, 220), fg=(40, 50, 60)):
    f = np.empty(size + (3,), np.uint8)
    f[:] = bg
    for y0, y1, x0, x1 in rects:
        f[y0:y1, x0:x1] = fg
    return f


def test_identical_frames_are_perfect():
    a = _frame([(10, 40, 20, 30)])
    q = frame_quality(a, a.copy(), _frame([]))
    assert q == {"ssim": 1.0, "iou": 1.0, "mae": 0.0}
    assert within_budget(q)


def test_silhouette_iou_of_shifted_shapes():
    empty = _frame([])
    a = _frame([(10, 40, 20, 30)])  # 30 x 10 pixels
    b = _frame([(10, 40, 25, 35)])  # shifted by 5: overlap 30 x 5, union 30 x 15
    q = frame_quality(a, b, empty)
    assert q["iou"] == pytest.approx(5 / 15)
    assert q["ssim"] < 0.95 and not within_budget(q)
    assert q["mae"] == pytest.approx(2 * 30 * 5 * np.mean([160, 160, 160]) / (60 * 80))
    assert frame_quality(empty, empty, empty)["iou"] == 1.0  # nobody in either


def test_ssim_falls_with_noise_and_silhouettes_ignore_small_differences():
    rng = np.random.default_rng(0)
    empty = _frame([])
    a = _frame([(10, 40, 20, 30), (5, 15, 50, 70)])
    last = 1.0
    for sigma in (2, 8, 30):
        b = np.clip(a.astype(float) + rng.normal(0, sigma, a.shape), 0, 255).astype(np.uint8)
        q = frame_quality(a, b, empty, threshold=120)
        assert q["ssim"] < last
        last = q["ssim"]
    assert np.array_equal(silhouette(a + 3, a), np.zeros(a.shape[:2], bool))  # within the threshold
    with pytest.raises(ValueError, match="one shape"):
        frame_quality(a, a[:10], empty)


def test_culled_frames_are_perfect():
    from oslecs import World
    from oslecs.camera import Camera
    from oslecs.humanoid import humanoid
    from oslecs.render import Renderer

    world = World()
    rng = np.random.default_rng(3)
    place = np.tile(np.eye(4), (60, 1, 1))
    place[:, 0, 3], place[:, 2, 3] = rng.uniform(-15, 15, 60), rng.uniform(-15, 15, 60)
    world.spawn(humanoid(), 60, clip="walk", time=rng.uniform(0, 1, 60), placement=place)
    world.step(0.0)
    cam = Camera(position=(0.0, 2.0, 8.0), target=(0.0, 1.0, 0.0))
    with Renderer(160, 90, ground_size=40.0) as full:
        a, empty = full.render(world, cam), full.render(World(), cam)
    with Renderer(160, 90, ground_size=40.0, culling=True) as culled:
        b = culled.render(world, cam)
    q = frame_quality(a, b, empty)
    assert q == {"ssim": 1.0, "iou": 1.0, "mae": 0.0}
    assert silhouette(a, empty).mean() > 0.02  # characters are in view

"""Pose sharing in the draw (World.set_instanced_sharing): characters that take a shared pose are
not skinned, their mesh is their leader's moved by the placements, and the renderer draws them
instanced: the frames are those of a world that skins every one of them."""

import numpy as np

from oslecs import World
from oslecs.camera import Camera
from oslecs.humanoid import humanoid

MODEL = humanoid()


def _crowd(instanced: bool, n=40, seed=1):
    world = World()
    rng = np.random.default_rng(seed)
    place = np.tile(np.eye(4), (n, 1, 1))
    a = rng.uniform(0, 2 * np.pi, n)
    place[:, 0, 0], place[:, 0, 2], place[:, 2, 0], place[:, 2, 2] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
    place[:, 0, 3], place[:, 2, 3] = rng.uniform(-6, 6, n), rng.uniform(-8, 2, n)
    ids = world.spawn(MODEL, n, clip="walk", time=rng.choice([0.0, 0.3, 0.6], n), placement=place)
    world.set_pose_sharing(ids, 0.1)
    world.set_instanced_sharing(instanced)
    world.step(0.0)
    return world, ids


def test_followers_are_not_skinned_and_their_mesh_is_the_leaders_moved():
    world, ids = _crowd(True)
    twin, _ = _crowd(False)
    before = world.vertices(MODEL).copy()
    world.step(1 / 30)
    twin.step(1 / 30)
    rows, leaders = world.instanced(MODEL)
    assert len(rows) > 30 and not np.any(np.isin(rows, leaders))
    after = world.vertices(MODEL)
    assert np.array_equal(after[rows], before[rows])  # not skinned
    np.testing.assert_array_equal(after[leaders], twin.vertices(MODEL)[leaders])  # their leaders are
    place = world.placements(MODEL).astype(np.float64)
    for f, lead in zip(rows, leaders):
        rel = place[f] @ np.linalg.inv(place[lead])
        moved = after[lead] @ rel[:3, :3].T + rel[:3, 3]
        np.testing.assert_allclose(moved, twin.vertices(MODEL)[f], atol=2e-4)  # the mesh it would have


def test_followers_with_effects_are_skinned_as_their_own():
    world, ids = _crowd(True)
    world.add_effect(ids[-10:], "lean", joints=["Spine"], angle=8.0)
    world.step(1 / 30)
    rows, leaders = world.instanced(MODEL)
    own = world.table(MODEL).effects[0].rows
    assert len(rows) and not np.any(np.isin(rows, own)) and not np.any(np.isin(leaders, own))
    world.set_instanced_sharing(False)
    world.step(1 / 30)
    assert len(world.instanced(MODEL)[0]) == 0


def test_instanced_frames_are_the_skinned_frames():
    from benchmarks.quality import frame_quality
    from oslecs.render import Renderer

    cam = Camera(position=(0.0, 3.0, 10.0), target=(0.0, 1.0, -3.0))
    frames = []
    for instanced in (False, True):
        world, ids = _crowd(instanced)
        with Renderer(320, 180, ground_size=40.0) as r:
            r.set_tint(MODEL, ids[::7], (1.0, 0.5, 0.5))  # some followers differ from their leader's tint
            for _ in range(3):
                world.step(1 / 30)
                frame = r.render(world, cam)
            empty = r.render(world, cam, characters=False)
        frames.append(frame)
        if instanced:
            assert len(world.instanced(MODEL)[0]) > 30
    q = frame_quality(frames[0], frames[1], empty)
    differ = np.count_nonzero(np.any(frames[0] != frames[1], axis=2))
    assert q["ssim"] > 0.999 and q["iou"] > 0.999 and differ <= 0.001 * frames[0].shape[0] * frames[0].shape[1], \
        (q, differ)

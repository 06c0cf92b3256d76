"""oslecs.model's Skeleton.joint (the one joint resolver) and oslecs.transforms' quaternion helpers."""

import numpy as np
import pytest

from oslecs import ApiError, Skeleton
from oslecs.transforms import (quat_between, quat_conjugate, quat_from_axis_angle, quat_multiply, quat_rotate,
                               quat_slerp, quat_to_matrix)


def _skeleton():
    names = ["Hips", "Spine", "Head", "Hand", "Hand"]  # a name that repeats
    return Skeleton(names, [-1, 0, 1, 2, 2], np.zeros((5, 3)), np.tile([0.0, 0, 0, 1], (5, 1)), np.ones((5, 3)))


def test_joint_by_name_index_or_name_at_index():
    sk = _skeleton()
    assert sk.joint("Spine") == 1 and sk.joint(2) == 2 and sk.joint(np.int64(0)) == 0
    assert sk.joint("Hand") == 3 and sk.joint("Hand@4") == 4  # the first of a repeated name, or the one named


@pytest.mark.parametrize("name, message", [
    ("Spin", "mask: no joint named 'Spin'; did you mean \"Spine\"?"),
    ("Zzz", "mask: no joint named 'Zzz'; the joints are: Hips, Spine, Head, Hand, Hand"),
    ("Hand@2", "mask: no joint named 'Hand@2'"),  # joint 2 is not called Hand
    (7, "mask: joint index 7 is outside the skeleton (0..4)"),
    (-1, "mask: joint index -1 is outside the skeleton"),
    (True, "mask: expected a joint name or index, got True"),
])
def test_an_unknown_joint_is_an_error_naming_the_argument(name, message):
    with pytest.raises(ApiError) as e:
        _skeleton().joint(name, "mask")
    assert str(e.value).startswith(message)


def test_quaternion_helpers_against_matrices():
    rng = np.random.default_rng(0)
    axis = rng.normal(size=(20, 3))
    a = quat_from_axis_angle(axis / np.linalg.norm(axis, axis=1, keepdims=True), rng.uniform(-3, 3, 20))
    b = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), rng.uniform(-3, 3, 20))
    v = rng.normal(size=(20, 3))
    np.testing.assert_allclose(quat_rotate(a, v), np.einsum("nij,nj->ni", quat_to_matrix(a), v), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(a, quat_conjugate(a))), np.tile(np.eye(3), (20, 1, 1)),
                               atol=1e-12)
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    w = quat_rotate(a, u)
    np.testing.assert_allclose(quat_rotate(quat_between(u, w), u), w, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(quat_slerp(a, b, 0.0) * a, axis=1)), 1, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(quat_slerp(a, b, 1.0) * b, axis=1)), 1, atol=1e-9)
    half = quat_slerp(a, b, 0.5)  # halfway: the same angle to both ends
    np.testing.assert_allclose(np.abs(np.sum(half * a, axis=1)), np.abs(np.sum(half * b, axis=1)), atol=1e-9)

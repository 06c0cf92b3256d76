"""What each joint of a model is: a deforming bone, or a node that only organises the file.

A glTF file makes every node a joint (:mod:`oslecs.formats.gltf`), so a skeleton also holds the
armature node, the nodes that carry meshes, IK targets and poles and the ``_end`` leaves of an
exporter. None of them moves a vertex. :func:`deforming` tells them apart from the skin weights
alone, whatever the names say; the humanoid profile (:mod:`oslecs.profile`) finds roles among the
deforming joints only, and every other joint stays in the skeleton (and in a joint map) as it is.
"""

from __future__ import annotations

import numpy as np

from .model import Model


def skin_weight(model: Model) -> np.ndarray:
    """``(J,) float64``: the sum over vertices of each joint's skin weight (rigid parts weigh 1)."""
    mesh = model.mesh
    out = np.zeros(model.skeleton.num_joints)
    if mesh.num_vertices and len(mesh.palette_joints):
        weights = mesh.influence_weights.ravel().astype(np.float64)
        per_entry = np.bincount(mesh.influence_joints.ravel(), weights=weights, minlength=len(mesh.palette_joints))
        np.add.at(out, mesh.palette_joints, per_entry[:len(mesh.palette_joints)])
    return out


def weight_below(model: Model) -> np.ndarray:
    """``(J,) float64``: skin weight on each joint and all its descendants."""
    w = skin_weight(model)
    for j in range(model.skeleton.num_joints - 1, -1, -1):
        p = model.skeleton.parents[j]
        if p >= 0:
            w[p] += w[j]
    return w


def skin_joints(model: Model) -> np.ndarray:
    """``(J,) bool``: the joints a skin lists (glTF); every joint for formats without skins."""
    n = model.skeleton.num_joints
    palettes = model.metadata.get("skin_palettes")
    if not palettes:
        return np.ones(n, bool)
    out = np.zeros(n, bool)
    for start, count in palettes:
        out[model.mesh.palette_joints[start:start + count]] = True
    return out


def mesh_nodes(model: Model) -> np.ndarray:
    """``(J,) bool``: glTF nodes that carry a mesh (rigid or skinned)."""
    out = np.zeros(model.skeleton.num_joints, bool)
    joint_of_node = model.metadata.get("joint_of_node")
    for node, _, _ in model.metadata.get("primitive_sources", ()) if joint_of_node is not None else ():
        out[joint_of_node[node]] = True
    return out


def deforming(model: Model) -> np.ndarray:
    """``(J,) bool``: bones that move vertices, by their own weights or through their descendants.

    A bone is a joint a skin lists; armature nodes, mesh nodes, IK targets and poles without
    weights, and end leaves are not deforming. Formats without skins (BVH, MD5, models built in
    code) and meshes without weights count every joint: their end markers are told apart by name.
    """
    if not model.metadata.get("skin_palettes"):
        return np.ones(model.skeleton.num_joints, bool)  # BVH, MD5, built in code: every joint is a bone
    below = weight_below(model)
    if not below.any():
        return np.ones(model.skeleton.num_joints, bool)
    return skin_joints(model) & (below > 0)

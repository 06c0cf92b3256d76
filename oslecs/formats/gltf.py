"""glTF 2.0 loader (``.gltf`` with embedded or external buffers, ``.glb``).

The JSON document is read by pygltflib (the GLB container framing is checked here first, so that
a truncated or foreign file gets a precise message); buffers and accessors are decoded with numpy
in :mod:`.gltf_accessors`.

Mapping onto the asset model:

- every node is a skeleton joint (depth-first from the roots, the nodes nobody lists as a child,
  in index order), so props, armature nodes and mesh nodes animate like bones;
- every skin contributes a palette range (its joints and inverse bind matrices); a mesh on a
  node without a skin gets a palette entry for that node (identity inverse bind, weight 1);
- the primitives of every mesh node, in node index order, are concatenated into one
  :class:`~oslecs.model.SkinnedMesh`;
- translation/rotation/scale animation channels become clip tracks;
- morph targets (POSITION and NORMAL deltas; TANGENT ones are not used) become the mesh's
  :class:`~oslecs.morph.MorphTargets`, a channel per target of each node with a mesh (named by
  ``mesh.extras.targetNames``, prefixed by the node's name where several nodes have targets),
  with the node's default weights; ``weights`` animation channels become the clip's
  :class:`~oslecs.morph.MorphTrack` s.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import warnings
from pathlib import Path

import numpy as np

from ..errors import ApiError, FormatError, FormatWarning
from ..limits import MAX_MAGNITUDE
from ..model import ROTATION, SCALE, TRANSLATION, Clip, Material, Model, Primitive, Skeleton, SkinnedMesh, Texture
from ..procedural import vertex_normals
from ..transforms import compose_trs, decompose_trs, world_matrices
from . import check_readable
from .gltf_accessors import Accessors, decode_data_uri, external_path, index, is_object, need_list, need_object, uint

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
CHANNELS = {"translation": TRANSLATION, "rotation": ROTATION, "scale": SCALE}
FLOAT, UBYTE, USHORT, UINT, BYTE, SHORT = 5126, 5121, 5123, 5125, 5120, 5122


# --------------------------------------------------------------------------------------- container
def _read_glb(path: Path, data: bytes):
    """``(json text, BIN chunk bytes or None)`` of a GLB file, every length checked."""
    if len(data) < 12:
        raise FormatError(path, f"GLB header is truncated: {len(data)} bytes, expected 12", where="GLB header")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise FormatError(path, f"bad magic {magic!r}, expected b'glTF'", where="GLB header")
    if version != 2:
        raise FormatError(path, f"GLB version {version}, only version 2 (glTF 2.0) is supported",
                          where="GLB header")
    if length > len(data):
        raise FormatError(path, f"file is truncated: the GLB header says {length} bytes, the file has "
                                f"{len(data)}", where="GLB header")
    if length < len(data):
        warnings.warn(f"{path}: GLB header says {length} bytes, the file has {len(data)}; ignoring the rest",
                      FormatWarning, stacklevel=4)
    chunks = []
    pos = 12
    while pos < length:
        where = f"GLB chunk {len(chunks)}"
        if pos + 8 > length:
            raise FormatError(path, f"chunk header at byte {pos} runs past the end ({length} bytes)", where=where)
        size, kind = struct.unpack_from("<II", data, pos)
        if pos + 8 + size > length:
            raise FormatError(path, f"chunk of {size} bytes at byte {pos} runs past the end of the file "
                                    f"({length} bytes): truncated", where=where)
        chunks.append((kind, data[pos + 8:pos + 8 + size]))
        pos += 8 + size
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise FormatError(path, "the first GLB chunk must be the JSON chunk", where="GLB chunk 0")
    try:
        text = chunks[0][1].decode("utf-8")
    except UnicodeDecodeError as e:
        raise FormatError(path, f"JSON chunk is not UTF-8 ({e})", where="GLB chunk 0") from None
    bin_chunk = None
    if len(chunks) > 1 and chunks[1][0] == CHUNK_BIN:
        bin_chunk = chunks[1][1]
    return text, bin_chunk


class _Obj:
    """Attribute view of a JSON object (``obj.bufferView``); a missing member reads as None.

    A light stand-in for pygltflib's dataclasses with the same member names: decoding robot.glb's
    JSON through pygltflib's dataclasses_json costs about 2 s, this view a few milliseconds.
    """

    def __init__(self, d: dict):
        self.__dict__.update({k: _wrap(v) for k, v in d.items()})

    def __getattr__(self, name):  # only called for members the JSON does not have
        if name.startswith("__"):
            raise AttributeError(name)
        return None


def _wrap(v):
    if isinstance(v, dict):
        return _Obj(v)
    if isinstance(v, list):
        return [_wrap(x) for x in v]
    return v


def _attributes(path, prim, where) -> dict:
    a = prim.attributes
    if a is None:
        return {}
    if isinstance(a, dict):
        d = a
    elif is_object(a):
        d = vars(a)
    else:
        raise FormatError(path, f"expected an object, got {a!r}", where=f"{where}.attributes")
    return {k: v for k, v in d.items() if v is not None}


def _read_document(path: Path, reader: str = "json"):
    """``(document, BIN chunk or None)``; the document is a JSON view or a pygltflib.GLTF2."""
    data = path.read_bytes()
    if not data.strip():
        raise FormatError(path, "file is empty")
    if data[:4] == GLB_MAGIC or path.suffix.lower() == ".glb":
        text, bin_chunk = _read_glb(path, data)
    else:
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise FormatError(path, f"not a glTF JSON file: not UTF-8 ({e})") from None
        bin_chunk = None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(path, f"JSON syntax error: {e.msg} (column {e.colno})", line=e.lineno) from None
    if not isinstance(raw, dict):
        raise FormatError(path, f"the JSON document must be an object, got {type(raw).__name__}")
    asset = raw.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or not version.startswith("2."):
        raise FormatError(path, f"glTF version {version!r}; only glTF 2.x is supported", where="asset.version")
    if reader == "pygltflib":
        try:
            from pygltflib import GLTF2
        except ImportError:
            raise ApiError('reader="pygltflib" needs pygltflib: pip install "oslecs[pygltflib]"') from None

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                doc = GLTF2.gltf_from_json(text)
        except Exception as e:  # pygltflib raises whatever its dataclass decoding meets
            raise FormatError(path, f"malformed glTF document: {type(e).__name__}: {e}") from None
    else:
        doc = _Obj(raw)
    for name in ("nodes", "meshes", "skins", "accessors", "bufferViews", "buffers", "animations",
                 "materials", "textures", "images"):
        value = getattr(doc, name)
        if value is None:
            setattr(doc, name, [])
        elif not isinstance(value, list):
            raise FormatError(path, f"must be an array, got {type(value).__name__}", where=name)
        else:
            for i, item in enumerate(value):
                if isinstance(item, (int, float, str, list)) or item is None:
                    raise FormatError(path, f"must be an object, got {item!r}", where=f"{name}[{i}]")
    required = raw.get("extensionsRequired") or []
    unsupported = [x for x in required if x not in ("KHR_mesh_quantization", "KHR_texture_transform",
                                                     "KHR_materials_unlit")]
    if unsupported:
        raise FormatError(path, f"requires unsupported extension(s) {', '.join(map(str, unsupported))}",
                          where="extensionsRequired")
    return doc, bin_chunk


# ---------------------------------------------------------------------------------------- skeleton
def _vector(path, value, n, default, where):
    if value is None:
        return np.array(default, dtype=np.float64)
    try:
        v = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (n,) or not np.all(np.abs(v) <= MAX_MAGNITUDE):
        raise FormatError(path, f"expected {n} finite numbers (|x| <= 1e15), got {value!r}", where=where)
    return v


def _skeleton_order(path, nodes):
    """``(order, parent_node)``: nodes depth-first from the roots; hierarchy errors raised."""
    n = len(nodes)
    parent = [-1] * n
    for i, node in enumerate(nodes):
        children = node.children or []
        if not isinstance(children, list):
            raise FormatError(path, f"children must be an array, got {children!r}", where=f"nodes[{i}].children")
        for c in children:
            index(path, c, n, f"nodes[{i}].children", "nodes")
            if c == i:
                raise FormatError(path, f"node {i} lists itself as a child (a cycle)", where=f"nodes[{i}].children")
            if parent[c] >= 0:
                raise FormatError(path, f"node {c} is a child of both node {parent[c]} and node {i} "
                                        "(a node may have only one parent)", where=f"nodes[{i}].children")
            parent[c] = i
    order = []
    seen = [False] * n
    for root in range(n):
        if parent[root] >= 0:
            continue
        stack = [root]
        while stack:
            k = stack.pop()
            seen[k] = True
            order.append(k)
            stack.extend(reversed(nodes[k].children or []))
    if len(order) < n:
        start = seen.index(False)
        chain, k = [], start
        while k not in chain:
            chain.append(k)
            k = parent[k]
        loop = chain[chain.index(k):][::-1]  # parent before child
        m = loop.index(min(loop))
        loop = loop[m:] + loop[:m]
        raise FormatError(path, "node hierarchy has a cycle: " + " -> ".join(map(str, loop + loop[:1])),
                          where=f"nodes[{loop[-1]}].children")
    return order, parent


def _build_skeleton(path, doc, acc):
    nodes = doc.nodes
    order, parent_node = _skeleton_order(path, nodes)
    joint_of_node = [0] * len(nodes)
    for j, k in enumerate(order):
        joint_of_node[k] = j
    n = len(order)
    t = np.zeros((n, 3))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    s = np.ones((n, 3))
    names, parents = [], []
    for j, k in enumerate(order):
        node = nodes[k]
        names.append(node.name if isinstance(node.name, str) and node.name else f"node_{k}")
        parents.append(joint_of_node[parent_node[k]] if parent_node[k] >= 0 else -1)
        if node.matrix is not None:
            m = _vector(path, node.matrix, 16, None, f"nodes[{k}].matrix").reshape(4, 4).T
            t[j], q[j], s[j] = decompose_trs(m)
        else:
            t[j] = _vector(path, node.translation, 3, (0, 0, 0), f"nodes[{k}].translation")
            q[j] = _vector(path, node.rotation, 4, (0, 0, 0, 1), f"nodes[{k}].rotation")
            s[j] = _vector(path, node.scale, 3, (1, 1, 1), f"nodes[{k}].scale")
    parents = np.array(parents, dtype=np.int64)
    rest_world = world_matrices(parents, compose_trs(t, q, s)) if n else np.zeros((0, 4, 4))
    inverse_bind = np.linalg.inv(rest_world) if n else np.zeros((0, 4, 4))
    bound = np.zeros(n, dtype=bool)
    # Skin palettes: (start, joint skeleton indices, inverse binds), every skin in file order.
    palettes = []
    start = 0
    for si, skin in enumerate(doc.skins):
        w = f"skins[{si}]"
        joints = need_list(path, skin.joints, f"{w}.joints")
        if not joints:
            raise FormatError(path, "skin has no joints", where=f"{w}.joints")
        jidx = np.array([joint_of_node[index(path, x, len(nodes), f"{w}.joints", "nodes")] for x in joints],
                        dtype=np.int64)
        if skin.inverseBindMatrices is None:
            ibm = np.tile(np.eye(4), (len(joints), 1, 1))
        else:
            ibm = acc.read(skin.inverseBindMatrices, f"{w}.inverseBindMatrices", types=("MAT4",),
                           components=(FLOAT,))
            if len(ibm) < len(joints):
                raise FormatError(path, f"inverseBindMatrices has {len(ibm)} matrices for {len(joints)} joints",
                                  where=f"{w}.inverseBindMatrices")
            ibm = ibm[:len(joints)].reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
            if not np.all(np.isfinite(ibm)):
                raise FormatError(path, "inverse bind matrices are not finite", where=f"{w}.inverseBindMatrices")
        for j, m in zip(jidx, ibm):
            if not bound[j]:
                inverse_bind[j] = m
                bound[j] = True
        palettes.append((start, jidx, ibm))
        start += len(joints)
    # A mesh node named like a bone (robot.glb: "Torso" the node and "Torso" the joint) would
    # shadow the bone in every name lookup (masks, effects, attachments, scenes): where a name is
    # shared by skin joints and other nodes, the other nodes become "<name>@node<index>".
    counts = {}
    for name in names:
        counts[name] = counts.get(name, 0) + 1
    bone_names = {names[j] for j in range(n) if bound[j]}
    for j in range(n):
        if counts[names[j]] > 1 and not bound[j] and names[j] in bone_names:
            names[j] = f"{names[j]}@node{order[j]}"
    try:
        skeleton = Skeleton(names=tuple(names), parents=parents, rest_translation=t, rest_rotation=q,
                            rest_scale=s, inverse_bind=inverse_bind)
    except ValueError as e:
        raise FormatError(path, str(e), where="nodes") from None
    return skeleton, tuple(order), tuple(joint_of_node), palettes


# ------------------------------------------------------------------------------------------ meshes
def _triangles(path, indices, mode, where):
    if mode == 4:
        if len(indices) % 3:
            warnings.warn(f"{path}: {where}: {len(indices)} indices is not a multiple of 3; "
                          "ignoring the last ones", FormatWarning, stacklevel=5)
        return indices[:len(indices) // 3 * 3].reshape(-1, 3)
    n = len(indices) - 2
    if n <= 0:
        return np.zeros((0, 3), np.int64)
    i = np.arange(n)
    if mode == 5:  # strip: {v_i, v_(i+1+i%2), v_(i+2-i%2)}
        tri = np.stack([indices[i], indices[i + 1 + i % 2], indices[i + 2 - i % 2]], axis=1)
    else:  # fan: {v_(i+1), v_(i+2), v_0}
        tri = np.stack([indices[i + 1], indices[i + 2], np.full(n, indices[0])], axis=1)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return tri[keep]


def _texture(path, doc, acc, info, where):
    if info is None or info.index is None:
        return None
    ti = index(path, info.index, len(doc.textures), f"{where}.index", "textures")
    tex = doc.textures[ti]
    if tex.source is None:
        return None
    ii = index(path, tex.source, len(doc.images), f"textures[{ti}].source", "images")
    img = doc.images[ii]
    w = f"images[{ii}]"
    name = img.name or tex.name or f"image_{ii}"
    mime = img.mimeType or ""
    if img.bufferView is not None:
        return Texture(name=name, mime_type=mime, data=acc.image_bytes(img.bufferView, f"{w}.bufferView"))
    if isinstance(img.uri, str) and img.uri.startswith("data:"):
        data, uri_mime = decode_data_uri(path, img.uri, f"{w}.uri")
        return Texture(name=name, mime_type=mime or uri_mime, data=data)
    if isinstance(img.uri, str):
        if not mime:
            suffix = Path(img.uri).suffix.lower()
            mime = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(suffix, "")
        return Texture(name=name, mime_type=mime, path=str(external_path(path, img.uri)))
    return None


def _material(path, doc, acc, mi, cache):
    if mi in cache:
        return cache[mi]
    mat = doc.materials[mi]
    w = f"materials[{mi}]"
    pbr = need_object(path, mat.pbrMetallicRoughness, f"{w}.pbrMetallicRoughness")
    color = (1.0, 1.0, 1.0, 1.0)
    texture = None
    if pbr is not None:
        if pbr.baseColorFactor is not None:
            color = tuple(float(x) for x in _vector(path, pbr.baseColorFactor, 4, None,
                                                    f"{w}.pbrMetallicRoughness.baseColorFactor"))
        tw = f"{w}.pbrMetallicRoughness.baseColorTexture"
        texture = _texture(path, doc, acc, need_object(path, pbr.baseColorTexture, tw), tw)
    out = Material(name=mat.name or f"material_{mi}", base_color=color, texture=texture,
                   double_sided=bool(mat.doubleSided))
    cache[mi] = out
    return out


def _influences(path, acc, attrs, v, nj, where):
    """``(joints (V, 4n) skin-relative, weights (V, 4n))`` from every JOINTS_n/WEIGHTS_n pair."""
    js, ws = [], []
    k = 0
    while f"JOINTS_{k}" in attrs and f"WEIGHTS_{k}" in attrs:
        jw, ww = f"{where}.attributes.JOINTS_{k}", f"{where}.attributes.WEIGHTS_{k}"
        joints = acc.read_int(attrs[f"JOINTS_{k}"], jw, types=("VEC4",), components=(UBYTE, USHORT))
        weights = acc.read(attrs[f"WEIGHTS_{k}"], ww, types=("VEC4",), components=(FLOAT, UBYTE, USHORT))
        for name, a in ((jw, joints), (ww, weights)):
            if len(a) != v:
                raise FormatError(path, f"{len(a)} values for the {v} vertices of POSITION", where=name)
        if not np.all(np.isfinite(weights)):
            raise FormatError(path, "weights are not finite", where=ww)
        used = weights != 0
        if used.any() and joints[used].max() >= nj:
            bad = int(joints[used].max())
            raise FormatError(path, f"joint {bad} past the skin's {nj} joints", where=jw)
        js.append(np.where(used, joints, 0))  # zero-weight slots may hold any index
        ws.append(weights)
        k += 1
    return np.concatenate(js, axis=1), np.concatenate(ws, axis=1)


def _build_mesh(path, doc, acc, joint_of_node, palettes):
    parts = []  # per primitive: positions, normals, uvs, colors, joints (palette), weights
    prims, sources = [], []
    rigid = {}  # node -> palette index
    palette_joints = [p for _, jidx, _ in palettes for p in jidx]
    palette_ibm = [m for _, _, ibm in palettes for m in ibm]
    materials = {}
    morph_nodes, morph_parts = {}, []  # node -> (mesh, targets); (node, first vertex, [(dpos, dnrm)])
    vstart = 0
    for ni, node in enumerate(doc.nodes):
        if node.mesh is None:
            continue
        mi = index(path, node.mesh, len(doc.meshes), f"nodes[{ni}].mesh", "meshes")
        skin = None if node.skin is None else index(path, node.skin, len(doc.skins), f"nodes[{ni}].skin", "skins")
        mesh = doc.meshes[mi]
        for pi, prim in enumerate(need_list(path, mesh.primitives, f"meshes[{mi}].primitives", objects=True)):
            where = f"meshes[{mi}].primitives[{pi}]"
            mode = uint(path, prim.mode, f"{where}.mode", default=4)
            if mode in (0, 1, 2, 3):
                kind = ("points", "lines", "line loop", "line strip")[mode]
                warnings.warn(f"{path}: {where}: mode {mode} ({kind}) is not drawn as a surface; skipped",
                              FormatWarning, stacklevel=3)
                continue
            if mode > 6:
                raise FormatError(path, f"unknown primitive mode {mode}", where=f"{where}.mode")
            attrs = _attributes(path, prim, where)
            if "POSITION" not in attrs:
                warnings.warn(f"{path}: {where}: no POSITION attribute; skipped", FormatWarning, stacklevel=3)
                continue
            pos = acc.read(attrs["POSITION"], f"{where}.attributes.POSITION", types=("VEC3",))
            v = len(pos)
            if not np.all(np.isfinite(pos)):
                raise FormatError(path, "positions are not finite", where=f"{where}.attributes.POSITION")

            def attribute(name, types, components=None):
                a = acc.read(attrs[name], f"{where}.attributes.{name}", types=types, components=components)
                if len(a) != v:
                    raise FormatError(path, f"{len(a)} values for the {v} vertices of POSITION",
                                      where=f"{where}.attributes.{name}")
                return a

            if prim.indices is not None:
                idx = acc.read_int(prim.indices, f"{where}.indices", types=("SCALAR",)).reshape(-1)
                if idx.size and idx.max() >= v:
                    raise FormatError(path, f"index {int(idx.max())} past the primitive's {v} vertices",
                                      where=f"{where}.indices")
            else:
                idx = np.arange(v, dtype=np.int64)
            tri = _triangles(path, idx, mode, where)
            if "NORMAL" in attrs:
                nrm = attribute("NORMAL", ("VEC3",))
                length = np.linalg.norm(nrm, axis=1, keepdims=True)
                nrm = np.where(length > 0, nrm / np.where(length > 0, length, 1), nrm)
            else:
                nrm = vertex_normals(pos, tri)
            uv = attribute("TEXCOORD_0", ("VEC2",), (FLOAT, UBYTE, USHORT)) if "TEXCOORD_0" in attrs else None
            col = None
            if "COLOR_0" in attrs:
                col = attribute("COLOR_0", ("VEC3", "VEC4"), (FLOAT, UBYTE, USHORT))
                if col.shape[1] == 3:
                    col = np.concatenate([col, np.ones((v, 1))], axis=1)
            if skin is not None and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
                start, jidx, _ = palettes[skin]
                joints, weights = _influences(path, acc, attrs, v, len(jidx), where)
                joints = joints + start
            else:
                if skin is not None:
                    warnings.warn(f"{path}: {where}: node {ni} has a skin but the primitive has no "
                                  "JOINTS_0/WEIGHTS_0; it follows the node rigidly", FormatWarning, stacklevel=3)
                if ni not in rigid:
                    rigid[ni] = len(palette_joints)
                    palette_joints.append(joint_of_node[ni])
                    palette_ibm.append(np.eye(4))
                joints = np.full((v, 1), rigid[ni], np.int64)
                weights = np.ones((v, 1))
            targets = _targets(path, acc, prim, v, where)
            if targets:
                base = morph_nodes.setdefault(ni, (mi, len(targets)))
                if base[1] != len(targets):
                    raise FormatError(path, f"{len(targets)} morph targets where the mesh's first primitive has "
                                            f"{base[1]}", where=f"{where}.targets")
                morph_parts.append((ni, vstart, targets))
            elif ni in morph_nodes:
                raise FormatError(path, "no morph targets where the mesh's first primitive has "
                                        f"{morph_nodes[ni][1]}", where=f"{where}.targets")
            material = None
            if prim.material is not None:
                mat_i = index(path, prim.material, len(doc.materials), f"{where}.material", "materials")
                material = _material(path, doc, acc, mat_i, materials)
            prims.append(Primitive(name=f"{mesh.name or f'mesh_{mi}'}/{pi}", vertex_start=vstart, vertex_count=v,
                                   triangles=tri, material=material))
            sources.append((ni, mi, pi))
            parts.append((pos, nrm, uv, col, joints, weights))
            vstart += v
    k = max((p[4].shape[1] for p in parts), default=1)
    joints = np.zeros((vstart, k), np.int64)
    weights = np.zeros((vstart, k))
    row = 0
    for p in parts:
        n, kk = p[4].shape
        joints[row:row + n, :kk] = p[4]
        weights[row:row + n, :kk] = p[5]
        row += n
    # Strongest influence first; keep as many columns as the busiest vertex uses.
    if vstart:
        order = np.argsort(-weights, axis=1, kind="stable")
        joints = np.take_along_axis(joints, order, axis=1)
        weights = np.take_along_axis(weights, order, axis=1)
        zero = weights.sum(axis=1) <= 0
        weights[zero, 0] = 1.0  # three.js rule: a vertex without weight follows its first joint
        k = max(1, int((weights > 0).sum(axis=1).max()))
        joints, weights = joints[:, :k], weights[:, :k]

    def cat(i, width, fill):
        if all(p[i] is None for p in parts):
            return None
        return np.concatenate([p[i] if p[i] is not None else np.full((len(p[0]), width), fill) for p in parts]) \
            if parts else np.zeros((0, width))

    mesh = SkinnedMesh(
        positions=np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, 3)),
        normals=np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, 3)),
        influence_joints=joints, influence_weights=weights,
        palette_joints=np.array(palette_joints, dtype=np.int64).reshape(-1),
        palette_inverse_bind=np.array(palette_ibm, dtype=np.float64).reshape(-1, 4, 4),
        primitives=tuple(prims), uvs=cat(2, 2, 0.0), colors=cat(3, 4, 1.0),
        morphs=_morph_targets(path, doc, morph_nodes, morph_parts, joint_of_node),
    )
    channels, first = {}, 0  # morph node -> (its first channel, its channels)
    for ni, (_, count) in morph_nodes.items():
        channels[ni] = (first, count)
        first += count
    return mesh, tuple(sources), channels


def _targets(path, acc, prim, v, where) -> list:
    """``[(position deltas (V, 3), normal deltas (V, 3) or None)]``: the primitive's morph targets."""
    targets = prim.targets
    if targets is None:
        return []
    out = []
    for ti, target in enumerate(need_list(path, targets, f"{where}.targets")):
        tw = f"{where}.targets[{ti}]"
        if not isinstance(target, dict) and not is_object(target):
            raise FormatError(path, f"expected an object, got {target!r}", where=tw)
        attrs = target if isinstance(target, dict) else vars(target)
        deltas = []
        for name in ("POSITION", "NORMAL"):
            if attrs.get(name) is None:
                deltas.append(None)
                continue
            d = acc.read(attrs[name], f"{tw}.{name}", types=("VEC3",), components=(FLOAT, BYTE, SHORT))
            if len(d) != v:
                raise FormatError(path, f"{len(d)} deltas for the primitive's {v} vertices", where=f"{tw}.{name}")
            if not np.all(np.isfinite(d)):
                raise FormatError(path, "deltas are not finite", where=f"{tw}.{name}")
            deltas.append(d)
        out.append((np.zeros((v, 3)) if deltas[0] is None else deltas[0], deltas[1]))
    return out


def _default_weights(path, node, mesh, count, ni, mi) -> np.ndarray:
    """A morph node's default weights: ``node.weights``, else ``mesh.weights``, else 0 (glTF)."""
    for value, w in ((node.weights, f"nodes[{ni}].weights"), (mesh.weights, f"meshes[{mi}].weights")):
        if value is None:
            continue
        weights = np.asarray(need_list(path, value, w), dtype=object)
        if len(weights) != count or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                            and np.isfinite(x) for x in weights):
            raise FormatError(path, f"expected {count} finite numbers (one per morph target), got {value!r}", where=w)
        return weights.astype(np.float64)
    return np.zeros(count)


def _morph_targets(path, doc, morph_nodes, morph_parts, joint_of_node):
    """The mesh's :class:`~oslecs.morph.MorphTargets` (channels: each morph node's targets, in node
    order), or None."""
    if not morph_nodes:
        return None
    from ..morph import MorphTargets

    names, defaults, joints, start = [], [], [], {}
    several = len(morph_nodes) > 1
    for ni, (mi, count) in morph_nodes.items():
        node, mesh = doc.nodes[ni], doc.meshes[mi]
        start[ni] = len(names)
        extras = mesh.extras if is_object(mesh.extras) else None
        given = getattr(extras, "targetNames", None) if extras is not None else None
        own = [str(x) for x in given] if isinstance(given, list) and len(given) == count else \
            [str(k) for k in range(count)]
        label = node.name if isinstance(node.name, str) and node.name else f"node_{ni}"
        names += [f"{label}/{n}" if several else n for n in own]
        defaults.append(_default_weights(path, node, mesh, count, ni, mi))
        joints += [joint_of_node[ni]] * count
    if len(set(names)) != len(names):  # repeated targetNames: number them
        names = [f"{n}#{k}" if names.count(n) > 1 else n for k, n in enumerate(names)]
    entries = [[] for _ in names]
    for ni, first, targets in morph_parts:
        for k, (dpos, dnrm) in enumerate(targets):
            moved = np.flatnonzero(np.any(dpos != 0, axis=1) | (np.any(dnrm != 0, axis=1) if dnrm is not None
                                                                  else False))
            entries[start[ni] + k].append((first + moved, dpos[moved],
                                           dnrm[moved] if dnrm is not None else np.zeros((len(moved), 3))))
    counts = [sum(len(e[0]) for e in ch) for ch in entries]
    cat = (lambda i, w: np.concatenate([e[i] for ch in entries for e in ch]) if sum(counts)
           else np.zeros((0,) + ((w,) if w else ())))
    return MorphTargets(names=tuple(names), defaults=np.concatenate(defaults), joints=np.array(joints),
                        offsets=np.concatenate([[0], np.cumsum(counts)]), vertices=cat(0, 0), positions=cat(1, 3),
                        normals=cat(2, 3))


# -------------------------------------------------------------------------------------- animations
def _build_clips(path, doc, acc, joint_of_node, morph_channels):
    clips = {}
    n_nodes = len(doc.nodes)
    for ai, anim in enumerate(doc.animations):
        aw = f"animations[{ai}]"
        base = anim.name if isinstance(anim.name, str) and anim.name else f"animation_{ai}"
        name, dup = base, 0
        while name in clips:
            dup += 1
            name = f"{base}_{dup}"
        samplers = need_list(path, anim.samplers, f"{aw}.samplers", objects=True)
        decoded = {}
        tracks = {}
        morph = {}  # node -> MorphTrack
        for ci, ch in enumerate(need_list(path, anim.channels, f"{aw}.channels", objects=True)):
            cw = f"{aw}.channels[{ci}]"
            target = need_object(path, ch.target, f"{cw}.target")
            if target is None:
                raise FormatError(path, "channel has no target", where=cw)
            if not isinstance(target.path, str):
                raise FormatError(path, f"expected a string, got {target.path!r}", where=f"{cw}.target.path")
            if target.path == "weights":
                if target.node is not None:
                    node = index(path, target.node, n_nodes, f"{cw}.target.node", "nodes")
                    si = index(path, ch.sampler, len(samplers), f"{cw}.sampler", "samplers")
                    if node not in morph_channels:
                        warnings.warn(f"{path}: {cw}: a weights channel for node {node}, which has no morph targets; "
                                      "channel ignored", FormatWarning, stacklevel=3)
                        continue
                    morph[node] = _weights_track(path, acc, samplers[si], morph_channels[node],
                                                 f"{aw}.samplers[{si}]")
                continue
            if target.path not in CHANNELS:
                warnings.warn(f"{path}: {cw}.target.path: unsupported path {target.path!r}; channel ignored",
                              FormatWarning, stacklevel=3)
                continue
            if target.node is None:
                continue
            node = index(path, target.node, n_nodes, f"{cw}.target.node", "nodes")
            si = index(path, ch.sampler, len(samplers), f"{cw}.sampler", "samplers")
            channel = CHANNELS[target.path]
            key = (si, channel)
            if key not in decoded:
                decoded[key] = _sampler(path, acc, samplers[si], channel, f"{aw}.samplers[{si}]")
            joint = joint_of_node[node]
            if (joint, channel) in tracks:
                warnings.warn(f"{path}: {cw}: a second {target.path} channel for node {node}; the later one wins",
                              FormatWarning, stacklevel=3)
            tracks[(joint, channel)] = decoded[key]
        try:
            duration = max([float(t[0][-1]) for t in tracks.values()] + [float(m.times[-1]) for m in morph.values()],
                           default=0.0)
            keys = [np.asarray(t[0], np.float32) for t in tracks.values()] + [m.times for m in morph.values()]
            clip = Clip.from_tracks(name, len(doc.nodes), tracks, duration=duration,
                                    frame_count=len(np.unique(np.concatenate(keys))) if keys else 0)
        except ValueError as e:
            raise FormatError(path, str(e), where=aw) from None
        clips[name] = dataclasses.replace(clip, morph=tuple(morph[n] for n in sorted(morph))) if morph else clip
    return clips


def _weights_track(path, acc, sampler, channels, where):
    """A ``weights`` channel's sampler as a :class:`~oslecs.morph.MorphTrack` of the node's channels."""
    from ..morph import INTERPOLATIONS, MorphTrack

    interp = sampler.interpolation or "LINEAR"
    if not isinstance(interp, str) or interp not in INTERPOLATIONS:
        raise FormatError(path, f"unknown interpolation {interp!r} (expected LINEAR, STEP or CUBICSPLINE)",
                          where=f"{where}.interpolation")
    if sampler.input is None or sampler.output is None:
        raise FormatError(path, "sampler needs an input and an output accessor", where=where)
    times = acc.read(sampler.input, f"{where}.input", types=("SCALAR",), components=(FLOAT,)).reshape(-1)
    values = acc.read(sampler.output, f"{where}.output", types=("SCALAR",),
                      components=(FLOAT, BYTE, UBYTE, SHORT, USHORT), normalize=True).reshape(-1)
    first, count = channels
    per_key = 3 if interp == "CUBICSPLINE" else 1
    if len(values) != per_key * len(times) * count:
        raise FormatError(path, f"output has {len(values)} weights for {len(times)} key times x {count} morph "
                                f"targets ({interp} needs {per_key * len(times) * count})", where=where)
    try:
        return MorphTrack(channels=np.arange(first, first + count), times=times,
                          values=values.reshape(per_key * len(times), count), interpolation=INTERPOLATIONS[interp])
    except ValueError as e:
        raise FormatError(path, str(e), where=where) from None


def _sampler(path, acc, sampler, channel, where):
    interp = sampler.interpolation or "LINEAR"
    if not isinstance(interp, str) or interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
        raise FormatError(path, f"unknown interpolation {interp!r} (expected LINEAR, STEP or CUBICSPLINE)",
                          where=f"{where}.interpolation")
    if sampler.input is None or sampler.output is None:
        raise FormatError(path, "sampler needs an input and an output accessor", where=where)
    times = acc.read(sampler.input, f"{where}.input", types=("SCALAR",), components=(FLOAT,)).reshape(-1)
    if not np.all(np.isfinite(times)):
        k = int(np.flatnonzero(~np.isfinite(times))[0])
        raise FormatError(path, f"input key time {k} is {times[k]} (must be finite)", where=where)
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise FormatError(path, f"input key times must increase strictly: key {k + 1} ({times[k + 1]:g}) "
                                f"follows key {k} ({times[k]:g})", where=where)
    width = 4 if channel == ROTATION else 3
    if channel == ROTATION:
        values = acc.read(sampler.output, f"{where}.output", types=("VEC4",),
                          components=(FLOAT, BYTE, UBYTE, SHORT, USHORT), normalize=True)
    else:
        values = acc.read(sampler.output, f"{where}.output", types=("VEC3",))
    per_key = 3 if interp == "CUBICSPLINE" else 1
    if len(values) != per_key * len(times):
        raise FormatError(path, f"output has {len(values)} values for {len(times)} key times "
                                f"({interp} needs {per_key * len(times)})", where=where)
    if not np.all(np.isfinite(values)):
        k = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
        raise FormatError(path, f"output value {k} is not finite ({values[k].tolist()})", where=where)
    assert values.shape[1] == width
    return times, values, interp


# --------------------------------------------------------------------------------------------- load
def load(path: str | os.PathLike, **options) -> Model:
    """Load a ``.gltf`` / ``.glb`` file as a :class:`~oslecs.model.Model` (see the module doc).

    Option ``reader``: ``"json"`` (default, a direct view of the JSON) or ``"pygltflib"`` (the
    document decoded into pygltflib's dataclasses: same result, much slower on big files).
    """
    reader = options.pop("reader", "json")
    if options:
        raise ApiError(f"unknown option(s) for the glTF loader: {', '.join(sorted(options))} (it takes reader=)")
    if reader not in ("json", "pygltflib"):
        raise ApiError(f"reader must be 'json' or 'pygltflib', got {reader!r}")
    path = check_readable(path)
    try:
        doc, bin_chunk = _read_document(path, reader)
        acc = Accessors(path, doc, bin_chunk)
        skeleton, node_of_joint, joint_of_node, palettes = _build_skeleton(path, doc, acc)
        mesh, sources, morph_channels = _build_mesh(path, doc, acc, joint_of_node, palettes)
        clips = _build_clips(path, doc, acc, joint_of_node, morph_channels)
    except (FormatError, ApiError):
        raise
    except (TypeError, AttributeError, KeyError, IndexError, ValueError, OverflowError) as e:
        # A member of the wrong JSON type somewhere the checks above do not look.
        raise FormatError(path, f"malformed glTF document ({type(e).__name__}: {e})") from e
    generator = getattr(doc.asset, "generator", None) if is_object(doc.asset) else None
    metadata = {
        "format": "gltf",
        "generator": generator or "",
        "node_of_joint": node_of_joint,
        "joint_of_node": joint_of_node,
        "primitive_sources": sources,  # per Primitive: (node, mesh, primitive index in the mesh)
        "skin_palettes": tuple((start, len(jidx)) for start, jidx, _ in palettes),
    }
    return Model(name=path.stem, skeleton=skeleton, mesh=mesh, clips=clips, units="m", up_axis="+Y",
                 source=str(path), metadata=metadata)

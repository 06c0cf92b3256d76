"""Image quality of a frame drawn with level of detail against the same frame at full detail
(issue 23's budget: SSIM >= 0.95, silhouette IoU >= 0.97).

- **SSIM**: scikit-image's ``structural_similarity`` over the colour frame (7 x 7 Gaussian-free
  windows, data range 255), the mean over the image.
- **Silhouette IoU**: the characters' pixels in each frame, those that differ (by more than
  ``threshold`` in some channel) from the scene drawn without characters, intersected over their
  union; 1.0 when neither frame shows a character.
- **MAE**: the mean absolute difference per channel, in 0..255.
"""

from __future__ import annotations

import numpy as np

#: Budgets of issue 23 (against full detail).
SSIM_BUDGET = 0.95
IOU_BUDGET = 0.97


def silhouette(frame: np.ndarray, empty: np.ndarray, threshold: int = 8) -> np.ndarray:
    """``(H, W) bool``: pixels of ``frame (H, W, 3) uint8`` that differ from ``empty`` (the scene
    without its characters) by more than ``threshold`` in some channel."""
    d = np.abs(np.asarray(frame, np.int16) - np.asarray(empty, np.int16))
    return d.max(axis=2) > threshold


def frame_quality(reference: np.ndarray, candidate: np.ndarray, empty: np.ndarray, *, threshold: int = 8) -> dict:
    """``{"ssim", "iou", "mae"}`` of ``candidate`` against ``reference`` (both ``(H, W, 3) uint8``;
    ``empty``: the frame without characters, for the silhouettes)."""
    from skimage.metrics import structural_similarity

    ref = np.asarray(reference)
    cand = np.asarray(candidate)
    if ref.shape != cand.shape or ref.ndim != 3:
        raise ValueError(f"frames of one shape (H, W, 3) expected, got {ref.shape} and {cand.shape}")
    ssim = float(structural_similarity(ref, cand, channel_axis=2, data_range=255))
    a, b = silhouette(ref, empty, threshold), silhouette(cand, empty, threshold)
    union = np.count_nonzero(a | b)
    iou = 1.0 if union == 0 else np.count_nonzero(a & b) / union
    mae = float(np.mean(np.abs(ref.astype(np.int16) - cand.astype(np.int16))))
    return {"ssim": ssim, "iou": float(iou), "mae": mae}


def within_budget(q: dict) -> bool:
    return q["ssim"] >= SSIM_BUDGET and q["iou"] >= IOU_BUDGET


def full_detail(scene):
    """``scene`` (an :class:`oslecs.scene.Scene`, read) with every level-of-detail feature that
    changes pixels off: every character at its full mesh, no impostors (the models keep the levels
    they were read with, unused; culling changes no pixel, and stays)."""
    scene.data["level_of_detail"].update(mesh_levels=0, impostor_below_px=0)
    return scene


def scene_quality(path, *, frames=None, resolution=None, assets=None) -> dict:
    """Render the frames ``frames`` (``(start, stop)``; None: the scene's own) of the scene file
    ``path`` as it is (level of detail at its defaults) and at full detail, and compare them:
    ``{"frames", "ssim", "iou", "mae"}`` (the worst frame's SSIM and IoU, the mean MAE) and the
    milliseconds a frame took to render each way (``"ms_on"``, ``"ms_off"``)."""
    import tempfile
    from pathlib import Path

    from PIL import Image

    from oslecs.runner import run_scene
    from oslecs.scene import read_scene

    shots, ms = {}, {}
    with tempfile.TemporaryDirectory(prefix="oslecs-quality-") as tmp:
        for tag in ("on", "off", "empty"):
            scene = read_scene(path, assets=assets)
            if tag != "on":
                full_detail(scene)
            out = Path(tmp) / tag
            summary = run_scene(scene, out=out, frames=frames, resolution=resolution, quiet=True,
                                characters=tag != "empty")
            ms[tag] = summary["rendering"]
            shots[tag] = [np.asarray(Image.open(f).convert("RGB")) for f in sorted(out.glob("*.png"))]
    q = [frame_quality(a, b, e) for a, b, e in zip(shots["off"], shots["on"], shots["empty"], strict=True)]
    return {"frames": len(q), "ssim": min(x["ssim"] for x in q), "iou": min(x["iou"] for x in q),
            "mae": float(np.mean([x["mae"] for x in q])), "ms_on": ms["on"], "ms_off": ms["off"]}

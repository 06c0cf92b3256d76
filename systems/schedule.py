"""The frame's stages, in order: the one place that says what runs when."""

from __future__ import annotations

from .blending import blend_layers
from .clock import advance_clocks
from .effects import apply_post_effects, apply_pre_effects
from .local_to_model import local_to_model
from .pose_sharing import copy_shared_poses, share_poses
from .sampling import sample_clips
from .skinning import skin_meshes
from .update_rate import move_held_poses, schedule_updates

#: ``(name, stage)`` pairs; each stage is ``stage(table, dt)`` over one model's table.
FRAME = (
    ("schedule_updates", schedule_updates),
    ("advance_clocks", advance_clocks),
    ("share_poses", share_poses),
    ("sample_clips", sample_clips),
    ("blend_layers", blend_layers),
    ("copy_shared_poses", copy_shared_poses),
    ("apply_pre_effects", apply_pre_effects),
    ("local_to_model", local_to_model),
    ("apply_post_effects", apply_post_effects),
    ("move_held_poses", move_held_poses),
    ("skin_meshes", skin_meshes),
)

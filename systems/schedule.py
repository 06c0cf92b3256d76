"""The frame's stages, in order, each with what it reads and writes: the one place that says what
runs when. The benchmark's stage labels, the re-pose path and the tests derive from it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .blending import blend_layers
from .clock import advance_clocks
from .columns import agent_column_specs, column_specs
from .crowd import avoid_agents, drive_characters, move_agents, steer_agents
from .effects import apply_post_effects, apply_pre_effects
from .feet import plant_feet
from .local_to_model import local_to_model
from .morph import morph_weights
from .pose_sharing import copy_shared_poses, share_poses
from .sampling import sample_clips
from .skinning import skin_meshes
from .update_rate import move_held_poses, schedule_updates

_LOCAL = ("local_translation", "local_rotation", "local_scale")
_SAMPLED = ("layer_translation", "layer_rotation", "layer_scale")

#: A table's state besides its columns, by name: what it is and who sets it. Those of
#: BETWEEN_FRAMES are set between frames (by the World or a stage of the previous frame); the
#: others within a frame.
TABLE_STATE = {
    "time": "world time of this frame, seconds (World.step)",
    "entity": "entity id of each row (World.spawn, World.despawn)",
    "effects": "effect groups, applied in this order (World.add_effect)",
    "feet": "the feet group: characters, legs and lock state (World.plant_feet)",
    "ground": "the world's ground, a height field or None (World.set_ground)",
    "reduced_rate": "some row has update_every > 1 (World.set_update_rate)",
    "pose_sharing": "some row has share_step > 0 (World.set_pose_sharing)",
    "frame": "frames scheduled so far (schedule_updates)",
    "due": "this frame's due rows: None (every row) or (count, rows) (schedule_updates)",
    "skin_due": "held rows moved this frame, skinned too: None or (count, rows) (move_held_poses)",
    "shared": "this frame's shared poses: None or (count, pose rows, followers, leaders) (share_poses)",
    "instance_shared": "rows that take a shared pose are drawn from their leader's mesh, not skinned "
                       "(World.set_instanced_sharing)",
    "instanced": "this frame's rows drawn from another's mesh: None or (count, followers, leaders) (skin_meshes)",
}
BETWEEN_FRAMES = ("time", "entity", "effects", "feet", "ground", "reduced_rate", "pose_sharing", "frame",
                  "instance_shared")


@dataclass(frozen=True)
class Stage:
    """One stage of the frame: ``run(table, dt)`` over one model's table.

    ``reads`` and ``writes`` name the columns (:func:`systems.columns.column_specs`) it reads and
    writes (a column updated in place is in both); ``state_reads`` and ``state_writes`` the table
    state (:data:`TABLE_STATE`). ``rows`` says which rows it works on; ``repose``: it also runs
    when a table is re-posed between frames (a carrier moved: :meth:`oslecs.World.attach`).
    """

    name: str
    run: Callable
    label: str  # a short name for tables of timings
    reads: tuple = ()
    writes: tuple = ()
    state_reads: tuple = ()
    state_writes: tuple = ()
    rows: str = "every row"
    repose: bool = False


FRAME = (
    Stage("schedule_updates", schedule_updates, "sched", reads=("update_every",), writes=("update_due",),
          state_reads=("reduced_rate", "frame", "entity"), state_writes=("frame", "due", "skin_due"),
          rows="every row; nothing unless some row has update_every > 1"),
    Stage("advance_clocks", advance_clocks, "clocks",
          reads=("layer_clip", "layer_time", "layer_speed", "layer_mode", "layer_sync", "layer_weight",
                 "layer_fade_rate", "layer_weight_target", "layer_fade_out"),
          writes=("layer_time", "layer_sample_time", "layer_weight", "layer_fade_rate"),
          rows="every row (clocks and fades advance for held rows too)"),
    Stage("share_poses", share_poses, "share",
          reads=("share_step", "layer_clip", "layer_sample_time", "layer_weight", "layer_blend", "layer_mask",
                 "layer_reference"),
          writes=("layer_sample_time",), state_reads=("pose_sharing", "due"), state_writes=("shared",),
          rows="due rows; nothing unless some row has share_step > 0"),
    Stage("sample_clips", sample_clips, "sample", reads=("layer_clip", "layer_sample_time"), writes=_SAMPLED,
          state_reads=("due", "shared"), rows="due rows, one of each shared pose"),
    Stage("blend_layers", blend_layers, "blend",
          reads=("layer_clip", "layer_weight", "layer_blend", "layer_mask", "layer_reference") + _SAMPLED,
          writes=_LOCAL, state_reads=("due", "shared"), rows="due rows, one of each shared pose"),
    Stage("morph_weights", morph_weights, "morph",
          reads=("layer_clip", "layer_sample_time", "layer_weight", "layer_blend", "layer_mask", "layer_reference",
                 "morph_override"),
          writes=("morph_weights",), state_reads=("due",), rows="due rows; nothing for a model without morph targets"),
    Stage("copy_shared_poses", copy_shared_poses, "copy", reads=_LOCAL, writes=_LOCAL, state_reads=("shared",),
          rows="rows that take a shared pose"),
    Stage("apply_pre_effects", apply_pre_effects, "pre", reads=("layer_clip", "layer_sample_time") + _LOCAL,
          writes=_LOCAL, state_reads=("effects", "time", "due"), rows="due rows of each effect group"),
    Stage("local_to_model", local_to_model, "FK", reads=_LOCAL + ("placement",),
          writes=("placement_posed", "world_matrices"), state_reads=("due",), rows="due rows", repose=True),
    Stage("plant_feet", plant_feet, "feet", reads=_LOCAL + ("placement", "world_matrices", "update_due"),
          writes=("world_matrices",), state_reads=("feet", "ground", "time", "due"),
          rows="due rows of the feet group (legs locked, on the ground, by two-bone IK)", repose=True),
    Stage("apply_post_effects", apply_post_effects, "post",
          reads=("layer_clip", "layer_sample_time") + _LOCAL + ("world_matrices",), writes=("world_matrices",),
          state_reads=("effects", "time", "due"), rows="due rows of each effect group", repose=True),
    Stage("move_held_poses", move_held_poses, "held",
          reads=("update_due", "placement", "placement_posed", "world_matrices"),
          writes=("placement_posed", "world_matrices"), state_reads=("due",), state_writes=("skin_due",),
          rows="held rows whose placement changed", repose=True),
    Stage("skin_meshes", skin_meshes, "skin", reads=("world_matrices", "skin_enabled", "mesh_level", "morph_weights"),
          writes=("vertices", "normals", "level_vertices", "level_normals"),
          state_reads=("due", "skin_due", "instance_shared", "shared", "effects", "feet"), state_writes=("instanced",),
          rows="due rows and moved held rows, skinning on", repose=True),
)

#: The agents' stages (:mod:`systems.crowd`), run over the world's agents table once a frame before
#: the model tables; ``drive_characters`` writes the agents' characters' placements and gait layers
#: (table columns, named in ``state_writes``), which the tables' stages then read.
AGENT_FRAME = (
    Stage("steer_agents", steer_agents, "steer",
          reads=("agent_position", "agent_velocity", "agent_speed", "agent_max_accel", "agent_goal", "agent_cursor",
                 "agent_arrived", "agent_lateral", "agent_key", "agent_target"),
          writes=("agent_cursor", "agent_arrived", "agent_target", "agent_preferred"),
          rows="every agent (nothing in a frame of dt = 0)"),
    Stage("avoid_agents", avoid_agents, "avoid",
          reads=("agent_position", "agent_velocity", "agent_radius", "agent_preferred", "agent_max_speed"),
          writes=("agent_new_velocity",), rows="every agent (nothing in a frame of dt = 0)"),
    Stage("move_agents", move_agents, "move",
          reads=("agent_position", "agent_new_velocity", "agent_radius", "agent_heading", "agent_turn_rate"),
          writes=("agent_position", "agent_velocity", "agent_heading"), rows="every agent (nothing when dt = 0)"),
    Stage("drive_characters", drive_characters, "drive",
          reads=("agent_velocity", "agent_position", "agent_heading", "agent_gait_speed", "agent_base",
                 "agent_height"),
          writes=("agent_gait_speed",), state_writes=("placement", "layer_weight", "layer_speed"),
          rows="every agent's character"),
)


#: The stages that re-pose a table between frames (joint matrices and mesh from its local pose).
REPOSE = tuple(s for s in FRAME if s.repose)


def check(stages=FRAME, given=BETWEEN_FRAMES) -> list:
    """Problems of a stage order, as sentences: a column that is not one, or table state that no
    earlier stage (nor ``given``, the state set before the stages run) writes. Every column is
    written when a row is spawned, so any column may be read. (For :data:`AGENT_FRAME`, the columns
    are the agents table's and the state the model tables' columns it writes.)"""
    if stages is AGENT_FRAME:
        columns, state = set(agent_column_specs()), set(column_specs(1, 1, 1))
        return [f"{s.name}: {name!r} is not a column" for s in stages for name in s.reads + s.writes
                if name not in columns] + [f"{s.name}: {name!r} is not a table column" for s in stages
                                           for name in s.state_writes if name not in state]
    columns = set(column_specs(1, 1, 1))
    have = set(given)
    problems = []
    for s in stages:
        for name in s.reads + s.writes:
            if name not in columns:
                problems.append(f"{s.name}: {name!r} is not a column")
        for name in s.state_reads + s.state_writes:
            if name not in TABLE_STATE:
                problems.append(f"{s.name}: {name!r} is not table state")
        for name in s.state_reads:
            if name not in have:
                problems.append(f"{s.name} reads {name!r}, which no earlier stage writes")
        have |= set(s.state_writes)
    return problems

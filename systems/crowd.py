"""The agents' part of the frame, over the world's agents table (:class:`oslecs.agents.Agents`):
the stages of :data:`systems.schedule.AGENT_FRAME`, each ``run(agents, dt)``. A frame of dt = 0
(the first) only places the characters."""

from __future__ import annotations

import numpy as np

from oslecs.ground import ground_arrays

from .avoidance import avoid
from .gait import drive
from .steering import move, steer


def _cols(ag, *names):
    return tuple(ag.columns[n][: ag.count] for n in names)


def steer_agents(agents, dt: float) -> None:
    ag = agents
    if dt <= 0:
        return
    kind, start, count, param, points = ag.goals.compiled()
    steer(*_cols(ag, "agent_position", "agent_velocity", "agent_speed", "agent_max_accel", "agent_goal",
                 "agent_cursor", "agent_arrived", "agent_lateral", "agent_key", "agent_target"),
          kind, start, count, param, points, float(dt), ag.columns["agent_preferred"][: ag.count])


def avoid_agents(agents, dt: float) -> None:
    ag = agents
    if dt <= 0:
        return
    s = ag.settings
    pos, vel, rad, pref, ms, new = _cols(ag, "agent_position", "agent_velocity", "agent_radius", "agent_preferred",
                                         "agent_max_speed", "agent_new_velocity")
    avoid(pos, vel, rad, pref, ms, new, ag.segments, dt=float(dt), neighbour_distance=s.neighbour_distance,
          max_neighbours=s.max_neighbours, horizon=s.horizon, obstacle_horizon=s.obstacle_horizon,
          scratch=ag.scratch)


def move_agents(agents, dt: float) -> None:
    ag = agents
    if dt <= 0:
        return
    s = ag.settings
    rad = ag.columns["agent_radius"][: ag.count]
    ms = ag.columns["agent_max_speed"][: ag.count]
    og_start, og_items, ox0, oz0, ocell, onx, onz = ag.scratch.obstacles(ag.segments, ms, rad, s.obstacle_horizon)
    move(*_cols(ag, "agent_position", "agent_velocity", "agent_new_velocity", "agent_radius", "agent_heading",
                "agent_turn_rate"), ag.segments, og_start, og_items, ox0, oz0, ocell, onx, onz, float(dt))


_NO_LAYERS = np.zeros(0, np.int32)
_NO_SPEEDS = np.zeros(0, np.float64)


def drive_characters(agents, dt: float) -> None:
    ag = agents
    c = ag.columns
    h, x0, z0, inv = ground_arrays(ag.ground)
    for table, arows, trows in ag.groups:
        gait = getattr(table, "gait", None)
        if gait is not None and table.columns["layer_clip"].shape[1] <= int(np.max(gait.layers)):
            gait = None  # (layers removed under it: placements only)
        layers, speeds, durations, idle = ((gait.layers, gait.speeds, gait.durations, gait.idle_layer)
                                           if gait is not None else (_NO_LAYERS, _NO_SPEEDS, _NO_SPEEDS, -1))
        tc = table.columns
        drive(arows, trows, c["agent_velocity"], c["agent_position"], c["agent_heading"], c["agent_gait_speed"],
              c["agent_base"], c["agent_height"], tc["placement"], tc["layer_weight"], tc["layer_speed"],
              layers, speeds, durations, idle, gait.min_rate if gait else 1.0, gait.max_rate if gait else 1.0,
              float(dt), h, x0, z0, inv)

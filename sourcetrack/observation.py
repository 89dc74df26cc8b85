"""What a survey boat knows after each tracker cycle: the one message between the simulator
(or a real boat) and the search session.

It is deliberately what a ROS node on the boat would have: a clock, a GNSS position, the newest
sonde reading and when it was taken, the flow it measures, and whether the autopilot reports the
waypoint reached. The true source is never in it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Observation:
    t_s: float  # s since tracking started
    position_xy: tuple[float, float]  # m, where the newest probe was taken
    concentration: float  # the newest probe (kg/m³)
    probe_t_s: float  # s since tracking started, when the newest probe was taken
    new_probe: bool  # False when no probe arrived since the last observation (it is repeated)
    flow_velocity: tuple[float, float]  # m/s, measured on site
    arrived: bool  # the autopilot is within the acceptance radius of the commanded waypoint

"""Small typed records that the decision logic (planner, inspector, MPC, HDV rules) works on.

They carry no SUMO handles: the SUMO adapter fills them from libsumo, tests build them by hand.
Conventions, used everywhere in the package:

* positions are metres in the network frame, the roundabout centre at (0, 0), x east, y north;
* ``heading`` is radians, mathematical convention: 0 along +x, counter-clockwise positive
  (SUMO's own angle is degrees clockwise from north; the adapter converts);
* ``ring_lane`` is the circulating lane: 0 the outer lane (r = 26 m by default), 1 the inner lane
  (r = 22 m), ``None`` when the vehicle is not on the ring (on an approach or an outlet).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

VEHICLE_LENGTH = 4.7  # [m] passenger car (paper, Sec. VI)
VEHICLE_WIDTH = 2.1  # [m]


class Action(IntEnum):
    """The five discrete actions of the environment, in highway-env's order."""

    LANE_LEFT = 0  # towards the inner ring lane / the left lane of an arm
    IDLE = 1
    LANE_RIGHT = 2  # towards the outer ring lane / the right lane of an arm
    FASTER = 3
    SLOWER = 4


class Road(StrEnum):
    """Which part of the roundabout a vehicle is on."""

    APPROACH = "approach"  # an entrance arm, driving towards the ring
    RING = "ring"  # a circulating lane (or a junction inside the ring)
    OUTLET = "outlet"  # an exit arm, driving away from the ring


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of one vehicle at one instant."""

    id: str
    x: float  # [m]
    y: float  # [m]
    speed: float  # [m/s]
    heading: float  # [rad], 0 = +x, counter-clockwise
    road: Road = Road.RING
    ring_lane: int | None = None  # 0 outer, 1 inner; None off the ring
    lane_index: int = 0  # SUMO lane index on the current edge (0 = rightmost)
    arm: int | None = None  # arm index of the approach/outlet the vehicle is on
    exit_arm: int | None = None  # arm it leaves by, when known (the ego's target)
    accel: float = 0.0  # [m/s^2] last longitudinal acceleration
    length: float = VEHICLE_LENGTH  # [m]
    width: float = VEHICLE_WIDTH  # [m]
    # SUMO's vClass "emergency" (with its blue-light device): the inspector makes way for it
    emergency: bool = False

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.y)

    @property
    def polar_angle(self) -> float:
        """Angle of the position around the roundabout centre [rad], in (-pi, pi]."""
        return math.atan2(self.y, self.x)

    @property
    def radius(self) -> float:
        """Distance from the roundabout centre [m]."""
        return math.hypot(self.x, self.y)

    def distance_to(self, other: VehicleState) -> float:
        """Centre-to-centre distance [m]."""
        return math.hypot(other.x - self.x, other.y - self.y)


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """Where a vehicle is and how it is oriented: what a drawing of the scene needs."""

    id: str
    x: float  # [m] centre of the front bumper (SUMO's vehicle position)
    y: float  # [m]
    heading: float  # [rad], 0 = +x, counter-clockwise
    speed: float  # [m/s] SUMO's speed
    length: float = VEHICLE_LENGTH  # [m]
    width: float = VEHICLE_WIDTH  # [m]

    def corners(self) -> tuple[tuple[float, float], ...]:
        """The box's four corners [m]: front left, front right, rear right, rear left."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        hw = 0.5 * self.width
        fx, fy = self.x, self.y
        rx, ry = fx - self.length * c, fy - self.length * s
        return (
            (fx - hw * s, fy + hw * c),
            (fx + hw * s, fy - hw * c),
            (rx + hw * s, ry - hw * c),
            (rx - hw * s, ry + hw * c),
        )

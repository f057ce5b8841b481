"""The Foxglove `foxglove.PoseInFrame` message, so Foxglove's 3D panel can draw a plant's path.

Only the recorder writes it (derived from PlantState); it is never on the bus. Field names and
the JSON Schema follow Foxglove's published `PoseInFrame.json` (timestamp {sec, nsec},
frame_id, pose {position {x, y, z}, orientation {x, y, z, w}}); the schema is written out in
full because Foxglove recognises the type by its schema name and needs no $refs to resolve.
"""

from __future__ import annotations

import math
from typing import Any

import msgspec

from dqpid.schemas.messages import PlantState

POSE_IN_FRAME = "foxglove.PoseInFrame"  # schema name Foxglove recognises
WORLD_FRAME = "world"


class Time(msgspec.Struct, frozen=True):
    sec: int
    nsec: int


class Vector3(msgspec.Struct, frozen=True):
    x: float
    y: float
    z: float


class Quaternion(msgspec.Struct, frozen=True):
    x: float
    y: float
    z: float
    w: float


class Pose(msgspec.Struct, frozen=True):
    position: Vector3
    orientation: Quaternion


class PoseInFrame(msgspec.Struct, frozen=True):
    timestamp: Time
    frame_id: str
    pose: Pose


def _numbers(names: str, title: str) -> dict[str, Any]:
    keys = names.split()
    return {
        "title": title,
        "type": "object",
        "properties": {k: {"type": "number"} for k in keys},
        "required": keys,
    }


POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": POSE_IN_FRAME,
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
            },
        },
        "frame_id": {"type": "string"},
        "pose": {
            "title": "foxglove.Pose",
            "type": "object",
            "properties": {
                "position": _numbers("x y z", "foxglove.Vector3"),
                "orientation": _numbers("x y z w", "foxglove.Quaternion"),
            },
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}


def pose_from_state(state: PlantState, t_ns: int, frame_id: str = WORLD_FRAME) -> PoseInFrame:
    """The plant's pose at `t_ns`: ZYX Euler angles to a quaternion (level when a state from
    an older plant carries no roll and pitch)."""
    cy, sy = math.cos(0.5 * state.yaw_rad), math.sin(0.5 * state.yaw_rad)
    cp, sp = math.cos(0.5 * (state.pitch_rad or 0.0)), math.sin(0.5 * (state.pitch_rad or 0.0))
    cr, sr = math.cos(0.5 * (state.roll_rad or 0.0)), math.sin(0.5 * (state.roll_rad or 0.0))
    return PoseInFrame(
        timestamp=Time(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000),
        frame_id=frame_id,
        pose=Pose(
            position=Vector3(x=state.x_m, y=state.y_m, z=state.z_m),
            orientation=Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                                   z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy),
        ),
    )

"""The robot as a 3D scene for Foxglove: ``foxglove.FrameTransform`` and ``foxglove.SceneUpdate``.

Built from one ``truth`` record (where the physical robot is and how far it leans) and the
firmware's latest pitch estimate, so the 3D panel shows the real body beside a translucent ghost
of what the board believes: a gap between them is the attitude filter's error, at a glance.

Frames: ``world`` is the floor where the robot started (x forward at the start, z up);
``base_link`` is the axle, moved and turned by the truth's position and heading. The body is a
box from the axle up to twice the centre-of-mass height, pitched about the axle (+ leaning
forward, as the board's ``p``); the wheels are cylinders at half the track either side.

Messages are plain JSON objects in the shape of Foxglove's well-known schemas (times as
``{"sec", "nsec"}``), so one body serves an MCAP recording and the live server alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = [
    "FRAME_TRANSFORM_SCHEMA",
    "SCENE_UPDATE_SCHEMA",
    "RobotShape",
    "frame_transform",
    "scene_update",
]

_SCHEMA = "https://json-schema.org/draft/2020-12/schema"
_NUM = {"type": "number"}
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VECTOR3 = {"type": "object", "title": "foxglove.Vector3", "properties": {"x": _NUM, "y": _NUM, "z": _NUM}}
_QUATERNION = {
    "type": "object",
    "title": "foxglove.Quaternion",
    "properties": {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM},
}
_POSE = {"type": "object", "title": "foxglove.Pose", "properties": {"position": _VECTOR3, "orientation": _QUATERNION}}
_COLOR = {"type": "object", "title": "foxglove.Color", "properties": {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}}
_CUBE = {"type": "object", "title": "foxglove.CubePrimitive",
         "properties": {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}}  # fmt: skip
_CYLINDER = {"type": "object", "title": "foxglove.CylinderPrimitive",
             "properties": {"pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUM, "top_scale": _NUM,
                            "color": _COLOR}}  # fmt: skip
_ANY_LIST = {"type": "array", "items": {"type": "object"}}


def _schema(title: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"$schema": _SCHEMA, "title": title, "type": "object", "properties": properties}


#: ``foxglove.FrameTransform``: the axle's frame in the world.
FRAME_TRANSFORM_SCHEMA = _schema(
    "foxglove.FrameTransform",
    {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
)
_ENTITY = {
    "type": "object",
    "title": "foxglove.SceneEntity",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _TIME,
        "frame_locked": {"type": "boolean"},
        "metadata": _ANY_LIST,
        "arrows": _ANY_LIST,
        "cubes": {"type": "array", "items": _CUBE},
        "spheres": _ANY_LIST,
        "cylinders": {"type": "array", "items": _CYLINDER},
        "lines": _ANY_LIST,
        "triangles": _ANY_LIST,
        "texts": _ANY_LIST,
        "models": _ANY_LIST,
    },
}
#: ``foxglove.SceneUpdate``: the body, its ghost and the wheels, each an entity replaced every frame.
SCENE_UPDATE_SCHEMA = _schema(
    "foxglove.SceneUpdate", {"deletions": _ANY_LIST, "entities": {"type": "array", "items": _ENTITY}}
)

WORLD_FRAME = "world"
AXLE_FRAME = "base_link"
_BODY_DEPTH_M = 0.12  # front to back; the profile has no such dimension, and it only has to be seen
_WHEEL_WIDTH_M = 0.06
_TRUE_COLOR = {"r": 0.85, "g": 0.55, "b": 0.15, "a": 1.0}
_GHOST_COLOR = {"r": 0.2, "g": 0.55, "b": 1.0, "a": 0.35}
_WHEEL_COLOR = {"r": 0.15, "g": 0.15, "b": 0.15, "a": 1.0}
_ZERO_TIME = {"sec": 0, "nsec": 0}
#: A wheel's axis is the axle (y); a cylinder primitive's is z: a quarter turn about x.
_WHEEL_TURN = {"x": math.sqrt(0.5), "y": 0.0, "z": 0.0, "w": math.sqrt(0.5)}


@dataclass(frozen=True, slots=True)
class RobotShape:
    """The sizes the scene draws, from the profile's ``[robot]`` table."""

    wheel_radius_m: float
    com_height_m: float
    track_m: float


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def frame_transform(ns: int, x_m: float, y_m: float, heading_deg: float, shape: RobotShape) -> dict[str, Any]:
    """The axle frame at log time ``ns``: on the floor at (``x_m``, ``y_m``), turned by the heading."""
    half = math.radians(heading_deg) / 2
    return {
        "timestamp": _stamp(ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": AXLE_FRAME,
        "translation": {"x": x_m, "y": y_m, "z": shape.wheel_radius_m},
        "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
    }


def _body(pitch_deg: float, shape: RobotShape, color: dict[str, float]) -> dict[str, Any]:
    """The body box pitched about the axle: its centre at the centre of mass, + leaning forward."""
    th = math.radians(pitch_deg)
    reach = shape.com_height_m
    return {
        "pose": {
            "position": {"x": reach * math.sin(th), "y": 0.0, "z": reach * math.cos(th)},
            "orientation": {"x": 0.0, "y": math.sin(th / 2), "z": 0.0, "w": math.cos(th / 2)},
        },
        "size": {"x": _BODY_DEPTH_M, "y": shape.track_m * 0.8, "z": 2 * reach},
        "color": color,
    }


def _wheel(side: float, shape: RobotShape) -> dict[str, Any]:
    diameter = 2 * shape.wheel_radius_m
    return {
        "pose": {"position": {"x": 0.0, "y": side * shape.track_m / 2, "z": 0.0}, "orientation": _WHEEL_TURN},
        "size": {"x": diameter, "y": diameter, "z": _WHEEL_WIDTH_M},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": _WHEEL_COLOR,
    }


def _entity(ns: int, name: str, *, cubes: tuple[Any, ...] = (), cylinders: tuple[Any, ...] = ()) -> dict[str, Any]:
    return {
        "timestamp": _stamp(ns),
        "frame_id": AXLE_FRAME,
        "id": name,
        "lifetime": _ZERO_TIME,  # until replaced by the next update with the same id
        "frame_locked": True,
        "metadata": [],
        "arrows": [],
        "cubes": list(cubes),
        "spheres": [],
        "cylinders": list(cylinders),
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }


def scene_update(ns: int, true_pitch_deg: float, estimate_deg: float | None, shape: RobotShape) -> dict[str, Any]:
    """The scene at log time ``ns``: the body at its true pitch, the wheels, and (once the board
    has reported one) a ghost at the firmware's pitch estimate."""
    entities = [
        _entity(ns, "body", cubes=(_body(true_pitch_deg, shape, _TRUE_COLOR),)),
        _entity(ns, "wheels", cylinders=(_wheel(1.0, shape), _wheel(-1.0, shape))),
    ]
    if estimate_deg is not None:
        entities.append(_entity(ns, "estimate", cubes=(_body(estimate_deg, shape, _GHOST_COLOR),)))
    return {"deletions": [], "entities": entities}

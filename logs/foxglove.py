"""Foxglove's view of a run: JSON messages with Foxglove's well-known schemas, and a layout.

Foxglove does not decode msgpack, so the viewer (:mod:`logs.view`: the live
``swarm run --view`` / ``swarm view``, ``swarm replay --view``, and the file
written by ``swarm replay --export-foxglove``) sends these JSON channels:

``/scene``     ``foxglove.SceneUpdate`` per step: the map when the viewer knows
               it (filled obstacles over everything), the area monitored now
               (translucent), and each robot in its own colour: a sphere, its
               id and range as text, its visibility polygon and range circle,
               and an arrow to its next target.
``/explored``  ``foxglove.SceneUpdate``: everything any robot has seen so far.
``/coverage``  ``swarm.Coverage`` ``{timestamp, step, value, robots}`` per step:
               J, for the Plot panel.
``/events``    ``foxglove.Log``: ready, lost, stale, joined, done, ... for the
               Log panel, warnings for robots lost or stale.

The schemas follow Foxglove's published message definitions field for field (a
test parses the messages into the definitions shipped in the ``foxglove-sdk``
package); time is ``{sec, nsec}`` as in Foxglove's JSON. :func:`layout` is the
Foxglove layout (``docs/foxglove-layout.json``) that opens these panels.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

__all__ = [
    "SCHEMAS",
    "TOPICS",
    "SCENE_TOPIC",
    "EXPLORED_TOPIC",
    "COVERAGE_TOPIC",
    "EVENTS_TOPIC",
    "FRAME",
    "LOG_LEVEL",
    "arrow",
    "colour",
    "coverage_value",
    "deletion",
    "entity",
    "fill",
    "layout",
    "layout_json",
    "log_line",
    "loop",
    "outline",
    "sphere",
    "text",
    "time_of",
]

SCENE_TOPIC = "/scene"
EXPLORED_TOPIC = "/explored"
COVERAGE_TOPIC = "/coverage"
EVENTS_TOPIC = "/events"
FRAME = "world"


def _obj(props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": props}


_NUM = {"type": "number"}
_TIME = _obj({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj({"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_POINT3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})


def _arr(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_PRIMITIVES = {
    "arrows": _obj({"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM, "head_diameter": _NUM, "color": _COLOR}),
    "cubes": _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR}),
    "spheres": _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR}),
    "cylinders": _obj({"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR}),
    "lines": _obj(
        {
            "type": {"type": "integer", "enum": [0, 1, 2], "description": "LINE_STRIP 0, LINE_LOOP 1, LINE_LIST 2"},
            "pose": _POSE,
            "thickness": _NUM,
            "scale_invariant": {"type": "boolean"},
            "points": _arr(_POINT3),
            "color": _COLOR,
            "colors": _arr(_COLOR),
            "indices": _arr({"type": "integer", "minimum": 0}),
        }
    ),
    "triangles": _obj({"pose": _POSE, "points": _arr(_POINT3), "color": _COLOR, "colors": _arr(_COLOR), "indices": _arr({"type": "integer", "minimum": 0})}),
    "texts": _obj({"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUM, "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}}),
    "models": _obj(
        {
            "pose": _POSE,
            "scale": _VEC3,
            "color": _COLOR,
            "override_color": {"type": "boolean"},
            "url": {"type": "string"},
            "media_type": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
        }
    ),
}

_ENTITY = _obj(
    {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _TIME,
        "frame_locked": {"type": "boolean"},
        "metadata": _arr(_obj({"key": {"type": "string"}, "value": {"type": "string"}})),
        **{name: _arr(item) for name, item in _PRIMITIVES.items()},
    }
)

#: Schema name -> JSON Schema, registered with encoding "jsonschema".
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.SceneUpdate": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        **_obj(
            {
                "deletions": _arr(_obj({"timestamp": _TIME, "type": {"type": "integer", "enum": [0, 1]}, "id": {"type": "string"}})),
                "entities": _arr(_ENTITY),
            }
        ),
    },
    "foxglove.Log": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.Log",
        "description": "A log message",
        **_obj(
            {
                "timestamp": _TIME,
                "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5], "description": "UNKNOWN 0, DEBUG 1, INFO 2, WARNING 3, ERROR 4, FATAL 5"},
                "message": {"type": "string"},
                "name": {"type": "string"},
                "file": {"type": "string"},
                "line": {"type": "integer", "minimum": 0},
            }
        ),
    },
    "swarm.Coverage": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Coverage",
        "description": "Coverage J (fraction of the free area monitored) at one step",
        **_obj({"timestamp": _TIME, "value": _NUM, "step": {"type": "integer"}, "robots": {"type": "integer", "minimum": 0}}),
        "required": ["timestamp", "value", "step"],
    },
}

#: Topic -> the schema name its messages have.
TOPICS = {SCENE_TOPIC: "foxglove.SceneUpdate", EXPLORED_TOPIC: "foxglove.SceneUpdate", COVERAGE_TOPIC: "swarm.Coverage", EVENTS_TOPIC: "foxglove.Log"}

#: Event kind -> foxglove.Log level (INFO 2, WARNING 3, ERROR 4).
LOG_LEVEL = {"lost": 3, "stale": 3, "waiting": 3, "error": 4}


# The report's colours (matplotlib's tab10), so a robot looks the same in the figure and in Foxglove.
_PALETTE = [
    (0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157), (0.58, 0.404, 0.741),
    (0.549, 0.337, 0.294), (0.89, 0.467, 0.761), (0.498, 0.498, 0.498), (0.737, 0.741, 0.133), (0.09, 0.745, 0.812),
]  # fmt: skip


def colour(i: int) -> tuple[float, float, float]:
    """Robot ``i``'s colour (the i-th robot of the team)."""
    return _PALETTE[i % len(_PALETTE)]


def time_of(t_ns: int) -> dict[str, int]:
    t_ns = max(0, int(t_ns))
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, *, yaw: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}}


def _rgba(rgb: Sequence[float], a: float = 1.0) -> dict[str, float]:
    return {"r": float(rgb[0]), "g": float(rgb[1]), "b": float(rgb[2]), "a": a}


def _points(xy: np.ndarray, z: float) -> list[dict[str, float]]:
    # Millimetres are plenty for a view, and keep a frame of a few hundred polygons small.
    return [{"x": px, "y": py, "z": z} for px, py in np.round(np.asarray(xy, dtype=float), 3).tolist()]


def loop(points: np.ndarray, rgb: Sequence[float], *, z: float = 0.0, thickness: float = 0.05, a: float = 1.0) -> dict[str, Any]:
    """A closed polyline (``lines`` primitive, LINE_LOOP) through ``points``: (n, 2) metres."""
    return {
        "type": 1,  # LINE_LOOP
        "pose": _pose(),
        "thickness": thickness,
        "scale_invariant": False,
        "points": _points(points, z),
        "color": _rgba(rgb, a),
        "colors": [],
        "indices": [],
    }


def fill(geom: BaseGeometry, rgb: Sequence[float], *, z: float = 0.0, a: float = 1.0) -> list[dict[str, Any]]:
    """``geom`` (a polygon or multipolygon, holes kept) as filled ``triangles`` primitives."""
    out = []
    for part in getattr(geom, "geoms", [geom]):
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        tris = shapely.get_parts(shapely.constrained_delaunay_triangles(part))
        if len(tris) == 0:
            continue
        corners = np.concatenate([np.asarray(t.exterior.coords)[:3] for t in tris])
        out.append({"pose": _pose(), "points": _points(corners, z), "color": _rgba(rgb, a), "colors": [], "indices": []})
    return out


def outline(geom: BaseGeometry, rgb: Sequence[float], *, z: float = 0.0, thickness: float = 0.03, a: float = 1.0) -> list[dict[str, Any]]:
    """Every ring of ``geom`` (exteriors and holes) as line loops."""
    out = []
    for part in getattr(geom, "geoms", [geom]):
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        for ring in (part.exterior, *part.interiors):
            out.append(loop(np.asarray(ring.coords)[:-1], rgb, z=z, thickness=thickness, a=a))
    return out


def sphere(x: float, y: float, d: float, rgb: Sequence[float]) -> dict[str, Any]:
    return {"pose": _pose(x, y, d / 2), "size": {"x": d, "y": d, "z": d}, "color": _rgba(rgb)}


def text(x: float, y: float, z: float, label: str, rgb: Sequence[float]) -> dict[str, Any]:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 14.0, "scale_invariant": True, "color": _rgba(rgb), "text": label}


def arrow(start: Sequence[float] | np.ndarray, end: Sequence[float] | np.ndarray, rgb: Sequence[float], *, z: float = 0.05) -> dict[str, Any] | None:
    """An arrow from ``start`` to ``end`` (metres), or None if they (nearly) coincide."""
    dx, dy = float(end[0]) - float(start[0]), float(end[1]) - float(start[1])
    length = float(np.hypot(dx, dy))
    if length < 1e-3:
        return None
    head = min(0.15, 0.5 * length)
    return {
        "pose": _pose(float(start[0]), float(start[1]), z, yaw=float(np.arctan2(dy, dx))),
        "shaft_length": length - head,
        "shaft_diameter": 0.03,
        "head_length": head,
        "head_diameter": 0.09,
        "color": _rgba(rgb, 0.9),
    }


def entity(eid: str, t_ns: int, **prims: list[dict[str, Any]]) -> dict[str, Any]:
    """One ``foxglove.SceneEntity`` in the world frame, shown until replaced or deleted."""
    ent: dict[str, Any] = {
        "timestamp": time_of(t_ns),
        "frame_id": FRAME,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced
        "frame_locked": False,
        "metadata": [],
    }
    for name in _PRIMITIVES:
        ent[name] = prims.get(name, [])
    return ent


def deletion(eid: str, t_ns: int) -> dict[str, Any]:
    return {"timestamp": time_of(t_ns), "type": 0, "id": eid}  # MATCHING_ID


def coverage_value(J: float, step: int, t_ns: int, *, robots: int = 0) -> dict[str, Any]:
    return {"timestamp": time_of(t_ns), "value": float(J), "step": int(step), "robots": int(robots)}


def log_line(message: str, name: str, t_ns: int, *, level: int = 2) -> dict[str, Any]:
    """One ``foxglove.Log`` message (level INFO 2 unless given)."""
    return {"timestamp": time_of(t_ns), "level": level, "message": message, "name": name, "file": "", "line": 0}


def layout() -> dict[str, Any]:
    """The Foxglove layout of ``docs/foxglove-layout.json``: 3D scene, J plot, event log.

    The 3D panel looks straight down on the world frame (the floor plan), with
    the scene and the explored region on; the plot draws ``/coverage.value``
    against the step; the log shows ``/events``.
    """
    return {
        "configById": {
            "3D!swarm": {
                "cameraState": {
                    "perspective": False,
                    "distance": 30.0,
                    "phi": 0.0,
                    "thetaOffset": 0.0,
                    "target": [0.0, 0.0, 0.0],
                    "targetOffset": [0.0, 0.0, 0.0],
                    "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                    "fovy": 45.0,
                    "near": 0.5,
                    "far": 5000.0,
                },
                "followTf": FRAME,
                "followMode": "follow-none",
                "scene": {"backgroundColor": "#ffffff", "labelScaleFactor": 1.0},
                "layers": {"grid": {"layerId": "foxglove.Grid", "visible": False}},
                "topics": {SCENE_TOPIC: {"visible": True}, EXPLORED_TOPIC: {"visible": True}},
            },
            "Plot!coverage": {
                "paths": [{"value": f"{COVERAGE_TOPIC}.value", "enabled": True, "timestampMethod": "receiveTime", "label": "J"}],
                "xAxisVal": "custom",
                "xAxisPath": {"value": f"{COVERAGE_TOPIC}.step", "enabled": True},
                "minYValue": 0.0,
                "maxYValue": 1.0,
                "showLegend": True,
                "legendDisplay": "floating",
                "isSynced": True,
                "title": "coverage J",
            },
            "RosOut!events": {"topicToRender": EVENTS_TOPIC, "searchTerms": [], "minLogLevel": 1},
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "direction": "row",
            "first": "3D!swarm",
            "second": {"direction": "column", "first": "Plot!coverage", "second": "RosOut!events", "splitPercentage": 60},
            "splitPercentage": 65,
        },
    }


def layout_json() -> str:
    return json.dumps(layout(), indent=2) + "\n"

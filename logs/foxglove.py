"""Foxglove view of a run: JSON channels with Foxglove's well-known schemas.

Foxglove does not decode msgpack, so ``swarm replay LOG --export-foxglove OUT``
writes a second MCAP with JSON channels:

``/scene``     ``foxglove.SceneUpdate`` per step: boundary and obstacles as
               line loops, each robot as a sphere with its id as text, each
               visibility polygon as a line loop in the robot's colour.
``/coverage``  ``{timestamp, value}`` per step: J, for the Plot panel.

The schemas below follow Foxglove's published message definitions field for
field (a test checks them against the definitions shipped in the
``foxglove-sdk`` package); time is ``{sec, nsec}`` as in Foxglove's JSON.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from logs.reader import Recording
from logs.replay import parse_run, scenario_of
from swarm.domain.scenario import Scenario

__all__ = ["SCHEMAS", "scene_update", "coverage_value", "export_foxglove", "SCENE_TOPIC", "COVERAGE_TOPIC"]

SCENE_TOPIC = "/scene"
COVERAGE_TOPIC = "/coverage"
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
    "swarm.Coverage": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Coverage",
        "description": "Coverage J (fraction of the free area monitored) at one step",
        **_obj({"timestamp": _TIME, "value": _NUM, "step": {"type": "integer"}}),
        "required": ["timestamp", "value"],
    },
}

_PALETTE = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5)]


def _time(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _color(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def _loop(points: np.ndarray, rgb: tuple[float, float, float], *, z: float = 0.0, thickness: float = 0.05, a: float = 1.0) -> dict[str, Any]:
    return {
        "type": 1,  # LINE_LOOP
        "pose": _pose(),
        "thickness": thickness,
        "scale_invariant": False,
        "points": [{"x": float(px), "y": float(py), "z": z} for px, py in points],
        "color": _color(rgb, a),
        "colors": [],
        "indices": [],
    }


def _entity(eid: str, t_ns: int, **prims: list[dict[str, Any]]) -> dict[str, Any]:
    ent: dict[str, Any] = {
        "timestamp": _time(t_ns),
        "frame_id": FRAME,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced
        "frame_locked": False,
        "metadata": [],
    }
    for name in _PRIMITIVES:
        ent[name] = prims.get(name, [])
    return ent


def scene_update(sc: Scenario, poses: dict[str, tuple[float, float]], polygons: dict[str, np.ndarray], t_ns: int) -> dict[str, Any]:
    """One foxglove.SceneUpdate: the map, and each robot with its visibility polygon."""
    walls = [_loop(sc.boundary, (0.1, 0.1, 0.1), thickness=0.08)] + [_loop(o, (0.35, 0.35, 0.35), thickness=0.06) for o in sc.obstacles]
    entities = [_entity("map", t_ns, lines=walls)]
    for i, rid in enumerate(sc.ids):
        if rid not in poses:
            continue
        rgb = _PALETTE[i % len(_PALETTE)]
        x, y = poses[rid]
        d = 2.0 * sc.radius
        sphere = {"pose": _pose(x, y, sc.radius), "size": {"x": d, "y": d, "z": d}, "color": _color(rgb)}
        text = {"pose": _pose(x, y, 3 * sc.radius), "billboard": True, "font_size": 14.0, "scale_invariant": True, "color": _color(rgb), "text": rid}
        lines = [_loop(polygons[rid], rgb, z=0.01, thickness=0.03, a=0.9)] if len(polygons.get(rid, ())) >= 3 else []
        entities.append(_entity(f"robot/{rid}", t_ns, spheres=[sphere], texts=[text], lines=lines))
    return {"deletions": [], "entities": entities}


def coverage_value(J: float, step: int, t_ns: int) -> dict[str, Any]:
    return {"timestamp": _time(t_ns), "value": float(J), "step": step}


def export_foxglove(rec: Recording, out: str | Path) -> int:
    """Write the JSON channels of a recording to ``out``; returns the messages written."""
    sc = scenario_of(rec)
    log = parse_run(rec)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with open(out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="swarm-coverage foxglove export")
        for name, data in rec.metadata.items():
            w.add_metadata(name, data)
        ids = {name: w.register_schema(name, "jsonschema", json.dumps(schema).encode()) for name, schema in SCHEMAS.items()}
        scene = w.register_channel(SCENE_TOPIC, "json", ids["foxglove.SceneUpdate"])
        cov = w.register_channel(COVERAGE_TOPIC, "json", ids["swarm.Coverage"])
        for k in log.steps:
            t = log.targets[k]
            states = log.states.get(k, {})
            t_ns = t.t_ns or max((s.t_ns for s in states.values()), default=0)
            msg = scene_update(sc, {r: s.pose for r, s in states.items()}, {r: s.polygon for r, s in states.items()}, t_ns)
            w.add_message(scene, log_time=t_ns, publish_time=t_ns, data=json.dumps(msg).encode(), sequence=k)
            w.add_message(cov, log_time=t_ns, publish_time=t_ns, data=json.dumps(coverage_value(t.J, k, t_ns)).encode(), sequence=k)
            n += 2
        w.finish()
    return n

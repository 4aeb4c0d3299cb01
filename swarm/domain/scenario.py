"""Scenarios: TOML files describing the area, the team and the controller.

``load_scenario("office.toml")`` or ``load_scenario("convex")`` (a built-in
name) returns a frozen :class:`Scenario` or raises :class:`ScenarioError`
listing every problem found, each naming the file, the field and the value.

The coordinator must never see the obstacles: it is given
``scenario.mission()``, a :class:`Mission` holding only what a mission planner
would know (team, ranges, optimizer settings, free-area normalisation and the
operating area's bounding box).
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.validation import explain_validity

from swarm.domain.errors import ScenarioError
from swarm.domain.plugins import optimizer_names

__all__ = [
    "RobotSpec",
    "OptimizerSettings",
    "SensorSettings",
    "Scenario",
    "Mission",
    "load_scenario",
    "parse_scenario",
    "builtin_names",
]

@dataclass(frozen=True, slots=True)
class RobotSpec:
    id: str
    start: tuple[float, float]  # metres
    range: float  # r_i, metres


@dataclass(frozen=True, slots=True)
class OptimizerSettings:
    algorithm: str = "explore"  # the map-free explore-then-place controller; "cao" is the original work
    iterations: int = 300
    L: int = 21
    N: int = 30
    T_h: int = 10
    c: float = 0.2
    eta: float = 0.15
    hybrid_spsa_steps: int = 15


@dataclass(frozen=True, slots=True)
class SensorSettings:
    pose_noise: float = 0.0  # std of reported position, metres
    range_noise: float = 0.0  # std of radial error on the visibility boundary, metres


#: The motion limit, metres per step: each robot moves at most this far, straight, inside
#: its current visibility polygon shrunk by its radius (``[robot] max_step``).
DEFAULT_MAX_STEP = 0.25


@dataclass(frozen=True, slots=True)
class Mission:
    """What the coordinator may know: no obstacles, no map."""

    name: str
    seed: int
    robots: tuple[RobotSpec, ...]
    optimizer: OptimizerSettings
    radius: float  # robot body radius, metres
    free_area: float  # square metres, the J normaliser
    bounds: tuple[float, float, float, float]  # (xmin, ymin, xmax, ymax) of the operating area, metres
    pose_noise: float = 0.0  # std of each robot's localisation error, metres (the GPS spec)
    max_step: float = DEFAULT_MAX_STEP  # the most a robot moves in one step, metres (every controller)
    comm_radius: float = math.inf  # distributed runs: a robot uses the states of robots this close, metres

    @property
    def separation(self) -> float:
        """Minimum distance kept between reported positions, metres.

        Twice the body radius, plus 4 standard deviations of the difference of
        two robots' localisation errors (sqrt(2) * pose_noise per axis), so the
        true separation stays above 2 * radius with overwhelming probability.
        """
        return 2.0 * self.radius + 4.0 * math.sqrt(2.0) * self.pose_noise


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    boundary: np.ndarray  # (n, 2) metres
    obstacles: tuple[np.ndarray, ...]
    robots: tuple[RobotSpec, ...]
    optimizer: OptimizerSettings = field(default_factory=OptimizerSettings)
    sensor: SensorSettings = field(default_factory=SensorSettings)
    radius: float = 0.15
    max_step: float = DEFAULT_MAX_STEP  # metres per step, straight, for every controller
    comm_radius: float = math.inf  # distributed runs: a robot hears robots this close, metres
    source: str = "<memory>"  # file path or "builtin:<name>"
    text: str = ""  # the TOML it was loaded from, verbatim

    @property
    def starts(self) -> np.ndarray:
        """(M, 2) start positions, metres."""
        return np.array([r.start for r in self.robots], dtype=float)

    @property
    def ranges(self) -> np.ndarray:
        """(M,) sensing ranges, metres."""
        return np.array([r.range for r in self.robots], dtype=float)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    def world(self) -> Any:
        from swarm.domain.geometry import World

        return World(self.boundary, self.obstacles)

    def mission(self) -> Mission:
        xs, ys = self.boundary[:, 0], self.boundary[:, 1]
        return Mission(
            name=self.name,
            seed=self.seed,
            robots=self.robots,
            optimizer=self.optimizer,
            radius=self.radius,
            free_area=float(self.world().area),
            bounds=(float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())),
            pose_noise=self.sensor.pose_noise,
            max_step=self.max_step,
            comm_radius=self.comm_radius,
        )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with top-level fields or optimizer settings changed.

        ``algorithm``/``iterations`` (any OptimizerSettings field) go to the
        optimizer section; ``seed``/``name`` to the scenario itself.
        """
        opt_fields = {f.name for f in dataclasses.fields(OptimizerSettings)}
        opt = {k: v for k, v in changes.items() if k in opt_fields and v is not None}
        top = {k: v for k, v in changes.items() if k not in opt_fields and v is not None}
        sc = dataclasses.replace(self, **top)
        if opt:
            sc = dataclasses.replace(sc, optimizer=dataclasses.replace(sc.optimizer, **opt))
        problems = _check_optimizer(sc.optimizer, "command line")
        if "seed" in top and (isinstance(sc.seed, bool) or not isinstance(sc.seed, int) or not 0 <= sc.seed <= _MAX_SEED):
            problems.append(f"--seed: must be between 0 and 2^63 - 1, got {sc.seed}")
        if problems:
            raise ScenarioError(self.source, problems)
        return sc


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    files = resources.files("swarm.domain.scenarios")
    return sorted(p.name[: -len(".toml")] for p in files.iterdir() if p.name.endswith(".toml"))


def load_scenario(ref: str | Path) -> Scenario:
    """A scenario from a TOML path or a built-in name."""
    path = Path(ref)
    try:
        exists = path.exists()
    except OSError as exc:  # a name too long for the file system, ...
        raise ScenarioError(str(ref)[:80] + ("..." if len(str(ref)) > 80 else ""), [f"not a usable path: {exc.strerror or exc}"]) from exc
    if path.suffix != ".toml" and not exists and str(ref) in builtin_names():
        text = (resources.files("swarm.domain.scenarios") / f"{ref}.toml").read_text()
        return parse_scenario(text, source=f"builtin:{ref}", default_name=str(ref))
    if not exists:
        known = ", ".join(builtin_names())
        raise ScenarioError(str(ref), [f"no such file, and not a built-in scenario (built-ins: {known})"])
    if not path.is_file():
        raise ScenarioError(str(ref), ["not a regular file (a directory, FIFO or device cannot be a scenario)"])
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(ref), [f"cannot read: {exc}"]) from exc
    return parse_scenario(text, source=str(ref), default_name=path.stem)


# --- parsing -----------------------------------------------------------------------

_TOP = {"name", "seed", "environment", "robots", "optimizer", "sensor", "robot"}
_ENV = {"boundary", "obstacles"}
_ROBOT = {"start", "range", "id"}
_SENSOR = {f.name for f in dataclasses.fields(SensorSettings)}
_OPT = {f.name for f in dataclasses.fields(OptimizerSettings)}
_BODY = {"radius", "max_step", "comm_radius"}


class _Problems:
    def __init__(self) -> None:
        self.items: list[str] = []

    def add(self, where: str, what: str) -> None:
        self.items.append(f"{where}: {what}")


_LARGEST = 1e6  # no length, noise or gain in a scenario is this large; beyond it arithmetic overflows
_MAX_ROBOTS = 1024
_MAX_VERTICES = 4096  # boundary and obstacles together: visibility cost grows with the edges in range
_MAX_NOISE = 1.0  # metres of pose or range noise std: beyond it a sensor says nothing
_MAX_SEED = 2**63 - 1
_MAX_TEXT = 1 << 20  # bytes of scenario TOML
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
RESERVED_IDS = frozenset({"coordinator", "recorder", "launcher", "router", "replay", "viewer", "ca"})  # names of the run's other processes and certificates
_LIMITS = {"iterations": 10_000_000, "L": 1001, "N": 100_000, "T_h": 1_000_000, "hybrid_spsa_steps": 10_000_000}


def _type_name(v: object) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(
        type(v), type(v).__name__
    )


def _unknown(tbl: Mapping[str, Any], allowed: set[str], where: str, out: _Problems) -> None:
    for key in tbl:
        if key not in allowed:
            out.add(f"{where}{key}" if where else key, f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _number(v: object, where: str, out: _Problems, *, allow_inf: bool = False) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        out.add(where, f"expected a number, got {_type_name(v)} {v!r}")
        return None
    if allow_inf and v == math.inf:
        return math.inf
    if not math.isfinite(v):
        out.add(where, f"must be finite, got {v!r}")
        return None
    if abs(v) > _LARGEST:
        out.add(where, f"must be at most {_LARGEST:g} in size (metres, seconds and gains alike), got {v!r}")
        return None
    return float(v)


def _integer(v: object, where: str, out: _Problems) -> int | None:
    if isinstance(v, bool) or not isinstance(v, int):
        out.add(where, f"expected an integer, got {_type_name(v)} {v!r}")
        return None
    return v


def _point(v: object, where: str, out: _Problems) -> tuple[float, float] | None:
    if not isinstance(v, list) or len(v) != 2:
        out.add(where, f"expected a point [x, y], got {v!r}")
        return None
    x, y = _number(v[0], f"{where}[0]", out), _number(v[1], f"{where}[1]", out)
    if x is None or y is None:
        return None
    return (x, y)


def _polygon(v: object, where: str, out: _Problems) -> np.ndarray | None:
    if not isinstance(v, list):
        out.add(where, f"expected an array of [x, y] points, got {_type_name(v)} {v!r}")
        return None
    pts = [_point(p, f"{where}[{i}]", out) for i, p in enumerate(v)]
    if any(p is None for p in pts):
        return None
    arr = np.array(pts, dtype=float)
    if len(arr) > 1 and np.allclose(arr[0], arr[-1]):
        arr = arr[:-1]  # tolerate an explicitly closed ring
    if len(arr) < 3:
        out.add(where, f"a polygon needs at least 3 vertices, got {len(arr)}: {_fmt_polygon(arr)}")
        return None
    poly = Polygon(arr)
    # Collinearity, not area, marks a degenerate polygon: a bow-tie's two lobes
    # cancel to zero signed area too, and must be reported as self-intersecting.
    if np.linalg.matrix_rank(arr - arr[0]) < 2:
        out.add(where, f"degenerate polygon {_fmt_polygon(arr)} (zero area: collinear or repeated vertices)")
        return None
    if not poly.is_valid:
        out.add(where, f"invalid polygon {_fmt_polygon(arr)} ({explain_validity(poly)}); it must be simple, not self-intersecting")
        return None
    if poly.area <= 1e-12:
        out.add(where, f"degenerate polygon {_fmt_polygon(arr)} (zero area)")
        return None
    return arr


def _check_optimizer(o: OptimizerSettings, where: str) -> list[str]:
    out = _Problems()
    w = "optimizer." if where != "command line" else "--"
    known = optimizer_names()
    if o.algorithm not in known:
        out.add(f"{w}algorithm", f"unknown algorithm {o.algorithm!r} (installed: {', '.join(known)})")
    if o.iterations < 1:
        out.add(f"{w}iterations", f"must be at least 1, got {o.iterations}")
    if o.L < 3 or o.L % 2 == 0:
        out.add(f"{w}L", f"must be odd and at least 3, got {o.L}")
    if o.N < 1:
        out.add(f"{w}N", f"must be at least 1, got {o.N}")
    if o.T_h < 0:
        out.add(f"{w}T_h", f"must be non-negative, got {o.T_h}")
    if not o.c > 0:
        out.add(f"{w}c", f"must be positive, got {o.c}")
    if o.eta < 0:
        out.add(f"{w}eta", f"must be non-negative, got {o.eta}")
    if o.hybrid_spsa_steps < 0:
        out.add(f"{w}hybrid_spsa_steps", f"must be non-negative, got {o.hybrid_spsa_steps}")
    for name, most in _LIMITS.items():
        value = getattr(o, name)
        if isinstance(value, int | float) and value > most:
            out.add(f"{w}{name}", f"must be at most {most}, got {value}")
    for name in ("c", "eta"):
        value = getattr(o, name)
        if isinstance(value, int | float) and abs(value) > _LARGEST:
            out.add(f"{w}{name}", f"must be at most {_LARGEST:g}, got {value}")
    return out.items


def parse_scenario(text: str, *, source: str = "<memory>", default_name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text; ``source`` names it in errors."""
    if len(text) > _MAX_TEXT:
        raise ScenarioError(source, [f"{len(text)} characters: a scenario is at most {_MAX_TEXT} (1 MiB)"])
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, [f"not valid TOML: {exc}"]) from exc
    except RecursionError:
        raise ScenarioError(source, ["not valid TOML here: nested too deeply"]) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ScenarioError(source, [f"not valid TOML here: {exc}"]) from exc
    out = _Problems()
    _unknown(doc, _TOP, "", out)

    name = doc.get("name", default_name)
    if not isinstance(name, str) or not _NAME.match(name):
        # The name becomes a directory and a key expression: no path separators, no escapes.
        shown = name if not isinstance(name, str) or len(name) <= 80 else name[:80] + "..."
        out.add("name", f"must be 1-64 ASCII letters, digits, '_', '.' or '-', starting with a letter or digit; got {shown!r}")
        name = default_name if _NAME.match(default_name) else "scenario"
    seed = _integer(doc.get("seed", 0), "seed", out)
    if seed is not None and not 0 <= seed <= _MAX_SEED:
        out.add("seed", f"must be between 0 and 2^63 - 1, got {seed}")

    env = doc.get("environment")
    boundary: np.ndarray | None = None
    obstacles: list[np.ndarray] = []
    if not isinstance(env, dict):
        out.add("environment", "missing table [environment] with a boundary" if env is None else "expected a table")
    else:
        _unknown(env, _ENV, "environment.", out)
        if "boundary" not in env:
            out.add("environment.boundary", "missing")
        else:
            boundary = _polygon(env["boundary"], "environment.boundary", out)
        obs = env.get("obstacles", [])
        if not isinstance(obs, list):
            out.add("environment.obstacles", f"expected an array of polygons, got {_type_name(obs)}")
        else:
            for i, o in enumerate(obs):
                poly = _polygon(o, f"environment.obstacles[{i}]", out)
                if poly is not None:
                    obstacles.append(poly)
                    if boundary is not None and not Polygon(boundary).buffer(1e-9).contains(Polygon(poly)):
                        out.add(f"environment.obstacles[{i}]", f"{_fmt_polygon(poly)} lies (partly) outside the boundary")

    if boundary is not None and len(boundary) + sum(len(o) for o in obstacles) > _MAX_VERTICES:
        out.add("environment", f"{len(boundary) + sum(len(o) for o in obstacles)} vertices in the boundary and obstacles: at most {_MAX_VERTICES}")
    sensor = _section(doc, "sensor", SensorSettings, out)
    if sensor is not None:
        for fname in ("pose_noise", "range_noise"):
            if getattr(sensor, fname) > _MAX_NOISE:
                out.add(f"sensor.{fname}", f"must be at most {_MAX_NOISE:g} m, got {getattr(sensor, fname)}")
    optimizer = _section(doc, "optimizer", OptimizerSettings, out)
    body = doc.get("robot", {})
    radius = 0.15
    max_step = DEFAULT_MAX_STEP
    comm_radius = math.inf
    if not isinstance(body, dict):
        out.add("robot", f"expected a table, got {_type_name(body)}")
    else:
        _unknown(body, _BODY, "robot.", out)
        if "radius" in body:
            rv = _number(body["radius"], "robot.radius", out)
            if rv is not None and rv <= 0:
                out.add("robot.radius", f"must be positive, got {rv}")
            elif rv is not None:
                radius = rv
        if "max_step" in body:
            mv = _number(body["max_step"], "robot.max_step", out)
            if mv is not None and not mv > 0:
                out.add("robot.max_step", f"must be positive, got {mv}")
            elif mv is not None:
                max_step = mv
        if "comm_radius" in body:
            cv = _number(body["comm_radius"], "robot.comm_radius", out, allow_inf=True)
            if cv is not None and not cv > 0:
                out.add("robot.comm_radius", f"must be positive (inf: every robot hears every other), got {cv}")
            elif cv is not None:
                comm_radius = cv

    robots = _robots(doc.get("robots"), out)

    # Cross-field checks need the pieces above to be valid.
    if boundary is not None and len(out.items) == 0:
        outer = Polygon(boundary)
        holes = shapely.union_all([Polygon(o) for o in obstacles]) if obstacles else Polygon()
        free = outer.difference(holes)
        if free.is_empty:
            out.add("environment.obstacles", "cover the whole boundary: no free space is left")
        elif free.geom_type != "Polygon":
            parts = sorted((g.area for g in free.geoms), reverse=True)
            out.add(
                "environment.obstacles",
                f"split the free space into {len(parts)} disconnected regions "
                f"(areas {', '.join(f'{a:.2f}' for a in parts)} m^2); it must be one connected region",
            )
        else:
            for i, rb in enumerate(robots):
                pt = Point(rb.start)
                where = f"robots[{i}].start"
                if not outer.covers(pt):
                    out.add(where, f"{list(rb.start)} is outside the boundary")
                elif not holes.is_empty and holes.covers(pt):
                    out.add(where, f"{list(rb.start)} is inside an obstacle")
                elif free.boundary.distance(pt) < radius:
                    d = free.boundary.distance(pt)
                    out.add(where, f"{list(rb.start)} is {d:.3f} m from a wall or obstacle, closer than robot.radius {radius}")
            for i in range(len(robots)):
                for j in range(i + 1, len(robots)):
                    d = math.dist(robots[i].start, robots[j].start)
                    if d < 2 * radius:
                        out.add(
                            f"robots[{j}].start",
                            f"{list(robots[j].start)} is {d:.3f} m from robots[{i}] ({robots[i].id}), "
                            f"closer than twice robot.radius ({2 * radius})",
                        )

    if out.items:
        raise ScenarioError(source, out.items)
    assert boundary is not None and seed is not None and sensor is not None and optimizer is not None
    return Scenario(
        name=name,
        seed=seed,
        boundary=boundary,
        obstacles=tuple(obstacles),
        robots=tuple(robots),
        optimizer=optimizer,
        sensor=sensor,
        radius=radius,
        max_step=max_step,
        comm_radius=comm_radius,
        source=source,
        text=text,
    )


def _section(doc: Mapping[str, Any], key: str, cls: Any, out: _Problems) -> Any:
    tbl = doc.get(key, {})
    if not isinstance(tbl, dict):
        out.add(key, f"expected a table, got {_type_name(tbl)}")
        return None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _unknown(tbl, set(fields), f"{key}.", out)
    values: dict[str, Any] = {}
    before = len(out.items)
    for name, f in fields.items():
        if name not in tbl:
            continue
        v = tbl[name]
        where = f"{key}.{name}"
        if f.type == "int":
            iv = _integer(v, where, out)
            if iv is not None:
                values[name] = iv
        elif f.type == "float":
            fv = _number(v, where, out)
            if fv is not None:
                values[name] = fv
        else:
            if not isinstance(v, str):
                out.add(where, f"expected a string, got {_type_name(v)} {v!r}")
            else:
                values[name] = v
    if len(out.items) > before:
        return None
    obj = cls(**values)
    if cls is OptimizerSettings:
        out.items.extend(_check_optimizer(obj, key))
    else:
        for name, v in values.items():
            if v < 0:
                out.add(f"{key}.{name}", f"must be non-negative, got {v}")
    return obj


def _robots(v: object, out: _Problems) -> list[RobotSpec]:
    if v is None:
        out.add("robots", "missing: at least one [[robots]] entry is needed")
        return []
    if not isinstance(v, list) or not v:
        out.add("robots", f"expected a non-empty array of tables [[robots]], got {v!r}")
        return []
    if len(v) > _MAX_ROBOTS:
        out.add("robots", f"{len(v)} robots: a team has at most {_MAX_ROBOTS}")
        return []
    robots: list[RobotSpec] = []
    seen: dict[str, int] = {}
    for i, rb in enumerate(v):
        where = f"robots[{i}]"
        if not isinstance(rb, dict):
            out.add(where, f"expected a table, got {_type_name(rb)}")
            continue
        _unknown(rb, _ROBOT, f"{where}.", out)
        rid = rb.get("id", f"r{i + 1}")
        if not isinstance(rid, str) or not _ID.match(rid):
            out.add(f"{where}.id", f"must be 1-64 ASCII letters, digits, '-' or '_', got {rid!r}")
            rid = f"r{i + 1}"
        elif rid in RESERVED_IDS:
            out.add(f"{where}.id", f"{rid!r} is reserved (it names another process of the run: {', '.join(sorted(RESERVED_IDS))})")
        elif rid in seen:
            out.add(f"{where}.id", f"{rid!r} is already used by robots[{seen[rid]}]")
        seen.setdefault(rid, i)
        start = _point(rb["start"], f"{where}.start", out) if "start" in rb else None
        if "start" not in rb:
            out.add(f"{where}.start", "missing")
        rng = _number(rb["range"], f"{where}.range", out) if "range" in rb else None
        if "range" not in rb:
            out.add(f"{where}.range", "missing")
        elif rng is not None and rng <= 0:
            out.add(f"{where}.range", f"must be positive, got {rng}")
            rng = None
        if start is not None and rng is not None:
            robots.append(RobotSpec(id=rid, start=start, range=rng))
    return robots


def _fmt(values: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def _fmt_polygon(arr: np.ndarray, limit: int = 8) -> str:
    shown = ", ".join(_fmt(p) for p in arr[:limit])
    more = f", ... ({len(arr)} vertices)" if len(arr) > limit else ""
    return f"[{shown}{more}]"

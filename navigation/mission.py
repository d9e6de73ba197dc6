"""Waypoint missions: a YAML file `waypoints: [{x, y, yaw, dwell_s}]` (metres, radians, seconds) in the map frame."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import yaml

from datasets.transforms import radians_check
from navigation.errors import MissionError


@dataclass(frozen=True)
class Waypoint:
    x: float
    y: float
    yaw: float | None = None
    dwell_s: float = 0.0


def _number(value) -> float:
    """A YAML int or float; text ('8') and booleans (yes) are not coordinates, though float() takes them."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"not a number: {value!r}")
    return float(value)


def _not_a_mapping(data) -> str:
    """What a waypoint file holds instead of a mapping (yaml.safe_load reads a CSV as one string)."""
    if data is None:
        return "nothing"
    if isinstance(data, str):
        return "text, not YAML keys (a CSV?)"
    if isinstance(data, list):
        return "a bare list (put it under 'waypoints:')"
    return "a number" if isinstance(data, numbers.Number) else f"a {type(data).__name__}"


def parse_waypoints(data, source: str = "mission") -> list[Waypoint]:
    """A mapping with a `waypoints` list -> waypoints; names the bad entry."""
    if not isinstance(data, dict):
        raise MissionError(f"{source} holds {_not_a_mapping(data)}: expected 'waypoints: [{{x, y, yaw, dwell_s}}]' (YAML)")
    if not isinstance(data.get("waypoints"), list) or not data["waypoints"]:
        raise MissionError(f"{source}: expected a non-empty list under 'waypoints'")
    extra = sorted(set(data) - {"waypoints", "start"})
    if extra:
        raise MissionError(f"{source}: unknown key '{extra[0]}' (known: start, waypoints)")
    out = []
    for i, entry in enumerate(data["waypoints"]):
        if not isinstance(entry, dict):
            raise MissionError(f"{source}: waypoint {i} must be a mapping with x, y[, yaw, dwell_s]")
        unknown = sorted(set(entry) - {"x", "y", "yaw", "dwell_s"})
        if unknown:
            raise MissionError(f"{source}: waypoint {i} has unknown key '{unknown[0]}'")
        try:
            x, y = _number(entry["x"]), _number(entry["y"])
            yaw = None if entry.get("yaw") is None else _number(entry["yaw"])
            dwell = _number(entry.get("dwell_s", 0.0))
        except KeyError as exc:
            raise MissionError(f"{source}: waypoint {i} lacks '{exc.args[0]}'") from None
        except (TypeError, ValueError):
            raise MissionError(f"{source}: waypoint {i} has a non-numeric value") from None
        if not all(math.isfinite(v) for v in (x, y, dwell) + (() if yaw is None else (yaw,))):
            raise MissionError(f"{source}: waypoint {i} has a value that is not a finite number")
        if dwell < 0:
            raise MissionError(f"{source}: waypoint {i} has a negative dwell_s")
        why = None if yaw is None else radians_check(yaw, "yaw")
        if why:
            raise MissionError(f"{source}: waypoint {i} {why}")
        out.append(Waypoint(x, y, yaw, dwell))
    return out


@dataclass(frozen=True)
class Mission:
    """The waypoints, and the start pose (optional `start: {x, y, yaw}` in the file)."""

    waypoints: list[Waypoint]
    start: Waypoint | None = None


def load_mission(path: str | Path) -> Mission:
    path = Path(path)
    if not path.exists():
        raise MissionError(f"waypoint file not found: {path}")
    if path.is_dir():
        raise MissionError(f"waypoint file {path} is a folder")
    # a pipe (--waypoints <(...), /dev/stdin) is read as a file is
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MissionError(f"waypoint file {path} is not valid YAML: {str(exc).splitlines()[0]}") from None
    waypoints = parse_waypoints(data, str(path))
    start = None
    if data.get("start") is not None:
        start = parse_waypoints({"waypoints": [data["start"]]}, f"{path} start")[0]
    return Mission(waypoints, start)

"""Scenarios: terrain, start pose, a timed command script and duration, from TOML files.

A scenario file (``src/ddouble/scenarios/NAME.toml``)::

    name = "semi_fr"
    description = "one line"
    duration_s = 8.0

    [robot]
    start_xy_m = [0.0, 0.0]
    start_yaw_rad = 0.0

    [[commands]]            # velocity set-points, each held until the next
    t_s = 0.0
    vx_m_s = 0.0
    [[commands]]
    t_s = 0.5
    vx_m_s = 0.5            # also vy_m_s, yaw_rate_rad_s, body_height_m

    [terrain]
    ground_friction = 1.0
    [[terrain.elements]]
    type = "soft_tile"      # a registered element type: box | incline | soft_tile | pit
    name = "tile"           # addresses the element in overrides
    stiffness_n_m = 4905.0  # any field of the element's dataclass

Overrides address any value by a dotted path: ``terrain.tile.stiffness_n_m=3000``,
``commands.1.vx_m_s=1.0``, ``robot.start_yaw_rad=1.57``, ``duration_s=10``,
``terrain.pit.cover.stiffness_n_m=800``.  Unknown keys and ill-typed values are refused
with a message naming the key.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ddouble.io.config import did_you_mean
from ddouble.robot.types import Command
from ddouble.sim.terrain import InvalidElement, Terrain, TerrainElement, element_types

_COMMAND_KEYS = {"t_s", "vx_m_s", "vy_m_s", "yaw_rate_rad_s", "body_height_m"}


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key."""


@dataclass(frozen=True)
class Scenario:
    """A runnable scenario.

    Attributes:
        name: scenario name.
        description: one line.
        duration_s: simulated time.
        start_xy_m: robot start position.
        start_yaw_rad: robot start heading.
        commands: (time, command) set-points, sorted by time, each held until the next.
        terrain: the true terrain (the double's is derived with ``ideal_terrain``).
        element_names: name of each terrain element (same order as ``terrain.elements``).
        source: the validated data the scenario was built from (after overrides).
    """

    name: str
    description: str
    duration_s: float
    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    commands: tuple[tuple[float, Command], ...]
    terrain: Terrain
    element_names: tuple[str, ...]
    source: dict[str, Any]

    def command_at(self, t_s: float) -> Command:
        """The set-point in force at ``t_s``."""
        current = self.commands[0][1]
        for t, cmd in self.commands:
            if t <= t_s:
                current = cmd
            else:
                break
        return current


def scenario_dir() -> Path:
    """Folder of the shipped scenario files."""
    return Path(str(resources.files("ddouble") / "scenarios"))


def list_scenarios() -> list[tuple[str, str]]:
    """(name, description) of every shipped scenario."""
    out = []
    for path in sorted(scenario_dir().glob("*.toml")):
        data = _read_toml(path)
        out.append((path.stem, str(data.get("description", ""))))
    return out


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load a shipped scenario by name (or a TOML file by path) and apply overrides.

    Args:
        name_or_path: ``"semi_fr"`` or ``"path/to/file.toml"``.
        overrides: ``["terrain.tile.stiffness_n_m=3000", ...]``.

    Raises:
        ScenarioError: unknown scenario, malformed file, unknown key, bad value.
    """
    path = scenario_path(name_or_path)
    data = _read_toml(path)
    data.setdefault("name", path.stem)
    for item in overrides or []:
        apply_override(data, item)
    return build_scenario(data)


def scenario_path(name_or_path: str) -> Path:
    """The TOML file of a shipped scenario name (or the path itself).

    Raises:
        ScenarioError: no such scenario (with the valid names).
    """
    path = Path(name_or_path)
    if path.suffix:  # a file given by its path
        if path.is_dir():
            raise ScenarioError(f"scenario file {name_or_path} is a directory")
        if not path.exists():
            raise ScenarioError(
                f"scenario file {name_or_path} not found (a shipped scenario is named without "
                "'.toml'; `ddouble scenarios` lists them)"
            )
    else:
        path = scenario_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        names = [n for n, _ in list_scenarios()]
        hint = did_you_mean(name_or_path, names)
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}{hint}; shipped scenarios: {', '.join(names)}"
        )
    return path


def settable_keys(name_or_path: str) -> dict[str, Any]:
    """Every ``--set KEY=VALUE`` key of a scenario with its current value: top-level
    settings, then ``terrain.<element name>.<field>`` for each named terrain element."""
    data = _read_toml(scenario_path(name_or_path))
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in ("commands", "terrain", "name", "description"):
            out[key] = value

    def leaves(prefix: str, node: dict[str, Any]) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                leaves(f"{prefix}.{key}", value)
            else:
                out[f"{prefix}.{key}"] = value

    for i, entry in enumerate(data.get("terrain", {}).get("elements", [])):
        leaves(
            f"terrain.{_element_name(entry, i)}",
            {k: v for k, v in entry.items() if k not in ("type", "name")},
        )
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from exc


def _element_name(entry: dict[str, Any], index: int) -> str:
    return str(entry.get("name", f"{entry.get('type', 'element')}{index}"))


def apply_override(data: dict[str, Any], item: str) -> None:
    """Apply one ``dotted.key=value`` override to raw scenario data (in place)."""
    if "=" not in item:
        raise ScenarioError(f"override {item!r} must look like key=value")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    value = _parse_value(raw.strip())
    node: Any = data
    trail = []
    for i, part in enumerate(parts[:-1]):
        trail.append(part)
        if part == "elements" and trail[:-1] == ["terrain"]:
            node = node.setdefault("elements", [])
            continue
        if isinstance(node, list):
            node = _list_item(node, part, ".".join(trail))
        elif isinstance(node, dict):
            if trail == ["terrain", part] and i == 1:
                node = _named_element(data, part)
                continue
            if part not in node:
                if part in _nested_element_fields(node):
                    node[part] = {}  # an element inside an element (a pit's cover)
                elif i == 0 and part in ("robot", "terrain"):
                    node[part] = {}  # a known section the file leaves at its defaults
                else:
                    raise ScenarioError(f"unknown key {'.'.join(trail)!r} in override {item!r}")
            node = node[part]
        else:
            raise ScenarioError(f"key {'.'.join(trail)!r} is not a table in override {item!r}")
    last = parts[-1]
    if isinstance(node, list):
        raise ScenarioError(f"override {item!r} must address a field, not a list entry")
    if not isinstance(node, dict):
        raise ScenarioError(f"key {key!r} does not address a field")
    node[last] = value


def _list_item(node: list, part: str, where: str) -> Any:
    try:
        return node[int(part)]
    except (ValueError, IndexError):
        raise ScenarioError(f"{where!r}: no entry {part!r} (there are {len(node)})") from None


def _named_element(data: dict[str, Any], name: str) -> dict[str, Any]:
    elements = data.get("terrain", {}).get("elements", [])
    for i, entry in enumerate(elements):
        if _element_name(entry, i) == name:
            return entry
    if name == "ground_friction":
        raise ScenarioError("terrain.ground_friction is a value, not an element")
    names = [_element_name(e, i) for i, e in enumerate(elements)]
    raise ScenarioError(f"unknown terrain element {name!r}; this scenario has {names}")


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # a bare word: a string


def build_scenario(data: dict[str, Any]) -> Scenario:
    """Validate raw scenario data and build the :class:`Scenario`."""
    data = copy.deepcopy(data)
    allowed = {"name", "description", "duration_s", "robot", "commands", "terrain"}
    _no_unknown(data, allowed, "")
    duration = _number(data.get("duration_s", 10.0), "duration_s", positive=True)
    robot = data.get("robot", {})
    _no_unknown(robot, {"start_xy_m", "start_yaw_rad"}, "robot.")
    start_xy = _pair(robot.get("start_xy_m", [0.0, 0.0]), "robot.start_xy_m")
    start_yaw = _number(robot.get("start_yaw_rad", 0.0), "robot.start_yaw_rad")
    raw_cmds = data.get("commands") or [{"t_s": 0.0}]
    commands = []
    for i, c in enumerate(raw_cmds):
        if not isinstance(c, dict):
            raise ScenarioError(f"commands.{i} must be a table")
        _no_unknown(c, _COMMAND_KEYS, f"commands.{i}.")
        cmd = Command(
            vx_m_s=_number(c.get("vx_m_s", 0.0), f"commands.{i}.vx_m_s"),
            vy_m_s=_number(c.get("vy_m_s", 0.0), f"commands.{i}.vy_m_s"),
            yaw_rate_rad_s=_number(c.get("yaw_rate_rad_s", 0.0), f"commands.{i}.yaw_rate_rad_s"),
            body_height_m=_number(c.get("body_height_m", 0.28), f"commands.{i}.body_height_m"),
        )
        commands.append((_number(c.get("t_s", 0.0), f"commands.{i}.t_s"), cmd))
    commands.sort(key=lambda tc: tc[0])
    terrain_data = data.get("terrain", {})
    _no_unknown(terrain_data, {"ground_friction", "elements"}, "terrain.")
    elements, names = [], []
    for i, entry in enumerate(terrain_data.get("elements", [])):
        name = _element_name(entry, i)
        if name in names:
            raise ScenarioError(f"terrain element name {name!r} is used twice")
        elements.append(_build_element(entry, f"terrain.{name}"))
        names.append(name)
    terrain = Terrain(
        elements=tuple(elements),
        ground_friction=_number(
            terrain_data.get("ground_friction", 1.0), "terrain.ground_friction", positive=True
        ),
    )
    return Scenario(
        name=str(data.get("name", "scenario")),
        description=str(data.get("description", "")),
        duration_s=duration,
        start_xy_m=start_xy,
        start_yaw_rad=start_yaw,
        commands=tuple(commands),
        terrain=terrain,
        element_names=tuple(names),
        source=data,
    )


def _nested_element_fields(node: dict[str, Any]) -> Mapping[str, str]:
    """The fields of the element ``node`` describes that hold another element."""
    cls = element_types().get(node.get("type")) if isinstance(node.get("type"), str) else None
    return {} if cls is None else cls.nested_elements


def _build_element(entry: dict[str, Any], where: str) -> TerrainElement:
    """The registered element of ``entry["type"]`` from the entry's fields (the element
    validates itself; its refusal is reported at ``where``)."""
    types = element_types()
    kind = entry.get("type")
    if kind not in types:
        raise ScenarioError(f"{where}.type must be one of {sorted(types)}, got {kind!r}")
    cls = types[kind]
    kwargs = {}
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key, value in entry.items():
        if key in ("type", "name"):
            continue
        if key not in fields:
            raise ScenarioError(f"unknown key {where}.{key} (a {kind} has {sorted(fields)})")
        nested = cls.nested_elements.get(key)
        if nested is not None:
            kwargs[key] = (
                None
                if value is False
                else _build_element({"type": nested, **value}, f"{where}.{key}")
            )
            continue
        kwargs[key] = _coerce(value, fields[key], f"{where}.{key}")
    try:
        return cls(**kwargs)
    except InvalidElement as exc:
        raise ScenarioError(exc.at(where)) from None


def _coerce(value: Any, f: dataclasses.Field, where: str) -> Any:
    default = f.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(default, float | int):
        return _number(value, where)
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            raise ScenarioError(f"{where} must be a list of {len(default)} numbers, got {value!r}")
        return tuple(_number(v, where) for v in value)
    return value


def _no_unknown(d: dict[str, Any], allowed: set[str], prefix: str) -> None:
    if not isinstance(d, dict):
        raise ScenarioError(f"{prefix.rstrip('.') or 'scenario'} must be a table")
    for key in d:
        if key not in allowed:
            raise ScenarioError(f"unknown key {prefix}{key} (allowed: {sorted(allowed)})")


def _number(value: Any, where: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where} must be a number, got {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ScenarioError(f"{where} must be finite")
    if positive and value <= 0:
        raise ScenarioError(f"{where} must be > 0, got {value}")
    return value


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where} must be a list of 2 numbers, got {value!r}")
    return (_number(value[0], where), _number(value[1], where))

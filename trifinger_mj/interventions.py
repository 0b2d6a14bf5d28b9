"""Intervention variables, their spaces, sampling, validation, and how each one changes the simulation.

Spaces and distributions are data (assets/spaces.yaml); this module gives them types and meaning.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any, Mapping

import numpy as np

from trifinger_mj.paths import asset
from trifinger_mj.sim import DEFAULT_BLOCK_SIZE, FLOOR_HEIGHT, NUM_JOINTS, TriFingerSim
from trifinger_mj.yaml_files import load_yaml

# Name -> dimension. Positions are cylindrical (r, theta); goal_position adds the centre height z.
# A goal resting on the table is spelled the same in every space: z = NaN (None in YAML), z left out
# ([r, theta]), or z equal to half the goal's height; all three mean "resting", and the goal stays on the
# table when its size changes. A space whose z bound is NaN (A, B) keeps the goal resting; one with a z
# range (paper) also admits other heights.
VARIABLES: dict[str, int] = {
    "joint_positions": NUM_JOINTS,
    "block_size": 3,
    "block_mass": 1,
    "block_friction": 1,
    "floor_friction": 1,
    "block_position": 2,
    "block_yaw": 1,
    "goal_position": 3,
    "goal_yaw": 1,
    "goal_size": 3,
}

# What the position variables' numbers are, for error messages.
COORDINATES = {
    "block_position": "cylindrical r, theta about the arena centre, in m and rad",
    "goal_position": "cylindrical r, theta, z about the arena centre, in m and rad; z is the goal centre's "
                     "height above the table, NaN or left out for resting on it",
}
RESTING_TOLERANCE = 1e-6  # m: an explicit goal z this close to half the goal's height means "resting"

# Validity, as CausalWorld checks it after an intervention.
MAX_BLOCK_PENETRATION = 0.03  # m
MAX_ROBOT_PENETRATION = 0.0095  # m
ARENA_LOW = np.array([-0.15, -0.15, 0.0])  # floor-relative box that goals must half lie in
ARENA_HIGH = np.array([0.15, 0.15, 0.3])
MIN_GOAL_FRACTION_IN_ARENA = 0.5


class InfeasibleInterventionError(ValueError):
    """The values are in range, but the resulting configuration is physically invalid."""


@dataclass(frozen=True)
class Range:
    """Closed interval per dimension. NaN in goal_position's z means "resting on the floor"."""

    low: np.ndarray
    high: np.ndarray
    isotropic: bool = False  # sample one value for all dimensions

    def contains(self, value: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether `value` lies in the range; a NaN in the bound or the value ("resting", goal_position's z)
        is not compared here: resting_goal checks it against the goal's height."""
        known = ~np.isnan(self.low) & ~np.isnan(value)
        return bool(
            np.all(value[known] >= self.low[known] - tolerance)
            and np.all(value[known] <= self.high[known] + tolerance)
        )

    def covers(self, other: Range) -> bool:
        known = ~np.isnan(self.low) & ~np.isnan(other.low)
        resting = np.isnan(self.low)  # only NaN fits there, as in contains
        return bool(
            np.all(other.low[known] >= self.low[known] - 1e-9)
            and np.all(other.high[known] <= self.high[known] + 1e-9)
            and np.all(np.isnan(other.low[resting]))
        )

    def describe(self) -> str:
        resting = np.isnan(self.low)
        if resting.any():  # goal_position's z
            return Range(self.low[~resting], self.high[~resting]).describe() + " with z resting on the table"
        if np.array_equal(self.low, self.high, equal_nan=True):
            return f"fixed at {_fmt(self.low)}"
        if np.all(self.low == self.low[0]) and np.all(self.high == self.high[0]):
            each = f" in each of its {self.low.size} values" if self.low.size > 1 else ""
            return f"[{_fmt(self.low[:1])}, {_fmt(self.high[:1])}]{each}"
        return f"{_fmt(self.low)} to {_fmt(self.high)}"


Space = dict[str, Range]


def _fmt(array: np.ndarray) -> str:
    values = [f"{v:.4g}" for v in np.asarray(array, dtype=float).reshape(-1)]
    return values[0] if len(values) == 1 else "[" + ", ".join(values) + "]"


def _label(name: str) -> str:
    """A variable's name for messages, with its coordinates where it is a position."""
    return f"{name} ({COORDINATES[name]})" if name in COORDINATES else name


def _broadcast(name: str, value: Any) -> np.ndarray:
    dim = VARIABLES[name]
    array = np.array([np.nan if v is None else v for v in np.atleast_1d(np.asarray(value, dtype=object))], dtype=float)
    if array.size == dim:
        return array
    if array.size and dim % array.size == 0:
        return np.tile(array, dim // array.size)
    raise ValueError(f"{name}: {array.size} values given, expected {dim} (or a divisor of it)")


def _parse_range(name: str, entry: Any) -> Range:
    if name not in VARIABLES:
        raise ValueError(f"unknown intervention variable {name!r}; allowed: {sorted(VARIABLES)}")
    if isinstance(entry, Mapping):
        low, high = _broadcast(name, entry["low"]), _broadcast(name, entry["high"])
        return _checked(name, Range(low, high, bool(entry.get("isotropic", False))))
    pair = isinstance(entry, (list, tuple)) and len(entry) == 2
    # [low, high]; a 2-value variable's range needs two lists, since [r, theta] alone is a fixed value.
    if pair and (VARIABLES[name] != 2 or all(isinstance(e, (list, tuple)) for e in entry)):
        return _checked(name, Range(_broadcast(name, entry[0]), _broadcast(name, entry[1])))
    value = _broadcast(name, entry)
    return Range(value, value.copy())


def _checked(name: str, rng: Range) -> Range:
    if np.any(rng.low > rng.high):
        raise ValueError(f"{name}: low {_fmt(rng.low)} exceeds high {_fmt(rng.high)}")
    return rng


@cache
def _spaces_file() -> dict[str, Any]:
    return load_yaml(asset("spaces.yaml"))


def _resolve(section: str, name: str, seen: tuple[str, ...] = ()) -> Space:
    entries = _spaces_file()[section]
    if name not in entries:
        raise ValueError(f"unknown {section[:-1]} {name!r}; allowed: {sorted(entries)}")
    if name in seen:
        raise ValueError(f"{section[:-1]} {name!r} is its own base")
    entry = dict(entries[name])
    space = dict(_resolve(section, entry.pop("base"), seen + (name,))) if "base" in entry else {}
    space.update({var: _parse_range(var, value) for var, value in entry.items()})
    return space


def union(a: Space, b: Space) -> Space:
    """Per-dimension union of two spaces (CausalWorld's A_B)."""
    return {
        name: Range(np.fmin(a[name].low, b[name].low), np.fmax(a[name].high, b[name].high))
        for name in a.keys() & b.keys()
    }


def space(name: str) -> Space:
    """An intervention space by name: "A", "B", "A_B" or "paper"."""
    if name == "A_B":
        return union(_resolve("spaces", "A"), _resolve("spaces", "B"))
    return _resolve("spaces", name)


def distribution(name: str) -> Space:
    """A sampling distribution by name (see assets/spaces.yaml), e.g. "size_advanced"."""
    return _resolve("distributions", name)


def protocol(name: str, base: Space) -> Space:
    """A CausalWorld evaluation protocol ("P0" to "P11") as a distribution on top of `base`."""
    protocols = _spaces_file()["protocols"]
    if name not in protocols:
        raise ValueError(f"unknown protocol {name!r}; allowed: {sorted(protocols, key=lambda p: int(p[1:]))}")
    dist = dict(base)
    for variable, space_name in protocols[name].items():
        source = space(space_name)
        dist.update(source if variable == "all" else {variable: source[variable]})
    return dist


def protocol_names() -> list[str]:
    return sorted(_spaces_file()["protocols"], key=lambda p: int(p[1:]))


def as_space(value: str | Mapping[str, Any], kind: str = "space") -> Space:
    """A space or distribution from a name or an inline mapping of variable -> bounds (as in the YAML)."""
    if isinstance(value, str):
        return space(value) if kind == "space" else distribution(value)
    return {name: entry if isinstance(entry, Range) else _parse_range(name, entry) for name, entry in value.items()}


def sample(dist: Space, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One draw from a distribution, uniform per dimension (fixed entries come back as they are)."""
    values = {}
    for name, r in dist.items():
        known = ~np.isnan(r.low)
        draw = np.full_like(r.low, np.nan)
        if r.isotropic:
            draw[known] = rng.uniform(r.low[known][0], r.high[known][0])
        else:
            draw[known] = rng.uniform(r.low[known], r.high[known])
        values[name] = draw
    return values


def validate(values: Mapping[str, Any], allowed: Space, tie_goal_size: bool = True) -> dict[str, np.ndarray]:
    """Check names, shapes and ranges; return the values as float arrays. Raises ValueError naming the problem.

    With `tie_goal_size` the goal's size follows the block's and cannot be set on its own.
    goal_position may be given as (r, theta): z comes back NaN, resting on the table. Its z is checked against
    the goal's height by resting_goal, once that height is known.
    """
    checked = {}
    for name, raw in values.items():
        if name not in VARIABLES:
            raise ValueError(f"unknown intervention variable {name!r}; allowed: {sorted(VARIABLES)}")
        if name not in allowed:
            raise ValueError(f"{name} cannot be intervened on in this space; allowed: {sorted(allowed)}")
        try:
            value = np.array([np.nan if v is None else v for v in np.atleast_1d(np.asarray(raw, dtype=object))
                              .reshape(-1)], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{_label(name)}: value {raw!r} is not numeric") from None
        if name == "goal_position" and value.size == 2:
            value = np.append(value, np.nan)  # z left out: resting on the table
        if value.size != VARIABLES[name]:
            also = " (or 2: r, theta, resting on the table)" if name == "goal_position" else ""
            raise ValueError(f"{_label(name)}: expected {VARIABLES[name]} values{also}, got {value.size} ({raw!r})")
        nan_allowed = np.zeros(value.size, bool)
        if name == "goal_position":
            nan_allowed[2] = True  # z: resting on the table
        if np.any(np.isnan(value) & ~nan_allowed) or np.any(np.isinf(value)):
            raise ValueError(f"{_label(name)}: value {_fmt(value)} is not finite")
        if not allowed[name].contains(value):
            raise ValueError(f"{_label(name)}: value {_fmt(value)} is outside the allowed range "
                             f"{allowed[name].describe()}")
        checked[name] = value
    if tie_goal_size and "goal_size" in checked and not np.array_equal(checked["goal_size"], checked.get("block_size")):
        raise ValueError(
            "goal_size is tied to block_size (tie_goal_size=True): intervene on block_size, "
            "or create the env with tie_goal_size=False"
        )
    return checked


def resting_goal(values: Mapping[str, np.ndarray], allowed: Space, goal_height: float,
                 tie_goal_size: bool = True) -> dict[str, np.ndarray]:
    """Check goal_position's z against the goal's height once `values` are applied; return the values with a
    resting goal's z as NaN. Raises ValueError naming the problem.

    The height is that of `values`' goal_size, else of their block_size if the goal is tied to it, else
    `goal_height` (the goal's current height). In every space a NaN z and a z equal to half that height both
    mean "resting on the table". A space that keeps the goal resting (NaN z bound) refuses any other z; in a
    space with a z range, a resting goal's centre height must lie in that range.
    """
    if "goal_position" not in values or "goal_position" not in allowed:
        return dict(values)
    position = np.asarray(values["goal_position"], dtype=float)
    size = values.get("goal_size", values.get("block_size") if tie_goal_size else None)
    height = float(goal_height if size is None else np.asarray(size, dtype=float).reshape(-1)[2])
    rest, z = height / 2, position[2]
    bound = allowed["goal_position"]
    label = _label("goal_position")
    if not np.isnan(z) and abs(z - rest) > RESTING_TOLERANCE:
        if np.isnan(bound.low[2]):
            raise ValueError(
                f"{label}: z = {z:.4g} m does not rest the goal on the table, and this space keeps it resting "
                f"there: give z = {rest:.4g} m (half the goal's {height:.4g} m height), NaN, or leave z out; or "
                "use a space with a height range (e.g. 'paper')")
        return dict(values)  # a height of its own, checked against the range by validate
    if not np.isnan(bound.low[2]) and not bound.low[2] - 1e-9 <= rest <= bound.high[2] + 1e-9:
        raise ValueError(f"{label}: resting on the table puts the goal's centre at z = {rest:.4g} m (half its "
                         f"height), outside the allowed range {_fmt(bound.low[2:])} to {_fmt(bound.high[2:])} m")
    return {**values, "goal_position": np.array([position[0], position[1], np.nan])}


def resting_distribution(dist: Space, allowed: Space, tie_goal_size: bool = True) -> Space:
    """`dist` with a fixed goal z that equals half the goal's fixed height written as resting (NaN), so that a
    space that keeps the goal resting accepts it; anything else comes back as it is."""
    goal, bound = dist.get("goal_position"), allowed.get("goal_position")
    if goal is None or bound is None or not np.isnan(bound.low[2]) or np.isnan(goal.low[2]) \
            or goal.low[2] != goal.high[2]:
        return dist
    size = dist.get("goal_size") if not tie_goal_size else dist.get("block_size")
    if size is not None and size.low[2] != size.high[2]:
        return dist  # a height that varies: no fixed z rests every draw on the table
    height = DEFAULT_BLOCK_SIZE[2] if size is None else size.low[2]
    if abs(goal.low[2] - height / 2) > RESTING_TOLERANCE:
        return dist
    low, high = goal.low.copy(), goal.high.copy()
    low[2] = high[2] = np.nan
    return {**dist, "goal_position": Range(low, high, goal.isotropic)}


def check_within(dist: Space, allowed: Space, label: str) -> None:
    """Fail early when a distribution reaches outside the space the env validates against."""
    for name, r in dist.items():
        if name not in allowed:
            raise ValueError(f"{label}: {name} cannot be intervened on in this space; allowed: {sorted(allowed)}")
        if not allowed[name].covers(r):
            raise ValueError(f"{label}: {_label(name)} range {r.describe()} is outside the allowed range "
                             f"{allowed[name].describe()}")


def yaw_of(quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def cylindrical(r: float, theta: float) -> np.ndarray:
    return np.array([r * np.cos(theta), r * np.sin(theta)])


def apply(sim: TriFingerSim, values: Mapping[str, np.ndarray], tie_goal_size: bool = True) -> None:
    """Write validated values into the simulation; variables left out keep their current values.

    A block whose size changes is put back on the floor; a tied goal follows the block's size, and a goal
    resting on the floor stays on it when its size changes.
    """
    goal_was_resting = abs(sim.goal_position[2] - (FLOOR_HEIGHT + sim.goal_size[2] / 2)) < 1e-9
    if "block_size" in values or "block_mass" in values:
        sim.set_block(values.get("block_size", sim.block_size), float(values.get("block_mass", [sim.block_mass])[0]))
    goal_size = values.get("goal_size", values.get("block_size") if tie_goal_size else None)
    if goal_size is not None:
        sim.set_goal_size(goal_size)
    if "block_friction" in values or "floor_friction" in values:
        sim.set_friction(
            float(values.get("block_friction", [sim.block_friction])[0]),
            float(values.get("floor_friction", [sim.floor_friction])[0]),
        )
    if "joint_positions" in values:
        sim.set_joint_positions(values["joint_positions"])
    if {"block_position", "block_yaw", "block_size"} & values.keys():
        xy = cylindrical(*values["block_position"]) if "block_position" in values else sim.block_position[:2]
        yaw = float(values["block_yaw"][0]) if "block_yaw" in values else yaw_of(sim.block_quat_wxyz)
        sim.set_block_pose(np.array([*xy, FLOOR_HEIGHT + sim.block_size[2] / 2]), yaw_quat(yaw))
    if {"goal_position", "goal_yaw"} & values.keys() or goal_size is not None:
        position = sim.goal_position.copy()
        if "goal_position" in values:
            r, theta, z = values["goal_position"]
            position = np.array([*cylindrical(r, theta), FLOOR_HEIGHT + z])
        on_floor = np.isnan(values["goal_position"][2]) if "goal_position" in values else goal_was_resting
        if on_floor:
            position[2] = FLOOR_HEIGHT + sim.goal_size[2] / 2
        yaw = float(values["goal_yaw"][0]) if "goal_yaw" in values else yaw_of(sim.goal_quat_wxyz)
        sim.set_goal_pose(position, yaw_quat(yaw))
    sim.forward()


def infeasibility(sim: TriFingerSim, goal_aabb: tuple[list[float], list[float]]) -> str | None:
    """Why the current configuration is invalid (CausalWorld's checks), or None if it is valid."""
    block_depth, robot_depth = sim.max_penetration()
    if block_depth > MAX_BLOCK_PENETRATION:
        return f"the block penetrates {block_depth * 100:.2f} cm (at most {MAX_BLOCK_PENETRATION * 100:.2f} cm)"
    if robot_depth > MAX_ROBOT_PENETRATION:
        return f"the robot penetrates {robot_depth * 100:.2f} cm (at most {MAX_ROBOT_PENETRATION * 100:.2f} cm)"
    floor = np.array([0.0, 0.0, FLOOR_HEIGHT])
    low, high = np.array(goal_aabb[0]) - floor, np.array(goal_aabb[1]) - floor
    inside = np.prod(np.clip(np.minimum(high, ARENA_HIGH) - np.maximum(low, ARENA_LOW), 0.0, None))
    fraction = inside / np.prod(high - low)
    if fraction < MIN_GOAL_FRACTION_IN_ARENA:
        centre = (low + high) / 2
        return (f"only {fraction:.0%} of the goal lies inside the arena (at least {MIN_GOAL_FRACTION_IN_ARENA:.0%}): "
                f"its box is centred at x, y, z = {_fmt(centre)} m (Cartesian, arena frame, z above the table), "
                f"the arena box spans x, y in [{ARENA_LOW[0]:g}, {ARENA_HIGH[0]:g}] m, z in "
                f"[{ARENA_LOW[2]:g}, {ARENA_HIGH[2]:g}] m")
    return None

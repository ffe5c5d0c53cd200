"""Machine description: kinematic chains of screw axes, joint limits, controller settings.

Read from a YAML file (see README, "Machine files"). Every key is checked as it is read and
unknown keys are refused, so that a typo never silently falls back to a default. User units
are mm and degrees; the :class:`Machine` holds SI-like internal units: mm and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fircnc.errors import FircncError
from fircnc.fir import ONE_FILTER

MACHINES_DIR = Path(__file__).resolve().parent.parent / "machines"
PACKAGED_MACHINES_DIR = Path(__file__).resolve().parent / "machines"
DEFAULT_MACHINE = "trunnion-ac"
MAX_SERVO_RATE = 100_000.0  # Hz; servo loops run at 1-32 kHz, and a window holds at most 500,000 ticks


@dataclass(frozen=True)
class Joint:
    """One joint of a chain, written as a screw axis at the home position.

    ``kind`` is ``"linear"`` or ``"rotary"``; ``axis`` a unit vector (base frame);
    ``origin`` a point on a rotary axis (mm); ``chain`` is ``"tool"`` or ``"workpiece"``.
    """

    name: str
    kind: str
    axis: tuple[float, float, float]
    origin: tuple[float, float, float]
    chain: str

    @property
    def is_rotary(self) -> bool:
        return self.kind == "rotary"

    @property
    def user_scale(self) -> float:
        """Factor from internal units (mm, rad) to user units (mm, deg)."""
        return 180.0 / math.pi if self.is_rotary else 1.0

    @property
    def unit(self) -> str:
        return "deg" if self.is_rotary else "mm"


@dataclass(frozen=True)
class JointLimits:
    """Limits of one joint in internal units: mm or rad, per s, s^2, s^3.

    ``minimum``/``maximum`` are None for an endless axis.
    """

    velocity: float
    acceleration: float
    jerk: float
    minimum: float | None = None
    maximum: float | None = None

    def as_array(self) -> np.ndarray:
        """(velocity, acceleration, jerk) as an array."""
        return np.array([self.velocity, self.acceleration, self.jerk])


@dataclass(frozen=True)
class Controller:
    """Controller settings: servo rate (Hz), FIR delays (s), tolerances (mm, rad), H (mm).

    ``fir_auto``: the delays are chosen per program from its feed and the joint limits
    (``fir: auto``), never shorter than ``fir_min_delay`` s (the machine's smoothing need).
    ``rapid_fir``: the delays (s) of rapids that blend (``rapid_fir``; a rapid between exact
    stops takes its own filters), as a controller's rapid traverse time constants are its own;
    None: the rapids run on ``fir_delays``. ``rapid_fir: auto`` is :func:`matched_rapid_fir`,
    each delay at least the machine's own (``fir`` where it is fixed).
    """

    servo_rate: float = 1000.0
    fir_delays: tuple[float, ...] = (0.100, 0.060)
    position_tolerance: float = 0.3
    orientation_tolerance: float = 0.03
    tool_offset: float = 1.0
    fir_auto: bool = False
    fir_min_delay: float = 0.0
    rapid_fir: tuple[float, ...] | None = None


def matched_rapid_fir(limits: tuple[JointLimits, ...] | list[JointLimits], floor: float = 0.0) -> tuple[float, float]:
    """FIR delays (s) for rapids matched to the joint limits (``rapid_fir: auto``): T1 = V / A
    and T2 = A / J, each the largest over the joints (any unit: the ratios are seconds), at least
    ``floor`` s. A rapid of one joint at its velocity V through these boxes then just reaches its
    acceleration V / T1 = A and jerk V / (T1 T2) = J: the double-S profile of its limits; the
    joints whose ratios are smaller stay within theirs."""
    t1 = max(lim.velocity / lim.acceleration for lim in limits)
    t2 = max(lim.acceleration / lim.jerk for lim in limits)
    return max(t1, floor), max(t2, floor)


@dataclass(frozen=True)
class Machine:
    """A 5-axis machine: joints in chain order (tool chain first), limits, controller."""

    name: str
    description: str
    joints: tuple[Joint, ...]
    limits: tuple[JointLimits, ...]
    tool_axis: tuple[float, float, float]
    controller: Controller
    source: str = ""

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def rotary_mask(self) -> np.ndarray:
        return np.array([j.is_rotary for j in self.joints])

    @property
    def user_scale(self) -> np.ndarray:
        """Per-joint factor from internal units to user units (1 or 180/pi)."""
        return np.array([j.user_scale for j in self.joints])

    def limit_table(self) -> np.ndarray:
        """(n_joints, 3) array of velocity, acceleration, jerk limits (internal units)."""
        return np.array([lim.as_array() for lim in self.limits])

    def ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits (internal units), -inf/+inf where endless."""
        low = np.array([-np.inf if lim.minimum is None else lim.minimum for lim in self.limits])
        high = np.array([np.inf if lim.maximum is None else lim.maximum for lim in self.limits])
        return low, high

    def past_range(self, joints: np.ndarray, columns: list[int] | None = None) -> np.ndarray:
        """How far (internal units) each joint value in ``joints`` (..., n; the joints ``columns``,
        all by default) lies past its range: <= 0 inside, -inf on an endless axis."""
        low, high = self.ranges()
        if columns is not None:
            low, high = low[columns], high[columns]
        return np.maximum(joints - high, low - joints)

    def index(self, joint_name: str) -> int:
        return self.joint_names.index(joint_name)


class _Reader:
    """Typed access to a YAML mapping that names the file and key in every error."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, key: str, message: str) -> FircncError:
        return FircncError(message, where=self.where, key=key)

    def mapping(self, value: Any, key: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be a mapping, got {type(value).__name__}")
        for k in value:
            if k not in allowed:
                raise self.fail(f"{key}.{k}" if key else str(k), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in sorted(required):
            if k not in value:
                raise self.fail(f"{key}.{k}" if key else k, "missing key")
        return value

    def number(self, value: Any, key: str, minimum: float | None = None, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be at least {minimum:g}, got {value:g}")
        return value

    def vector(self, value: Any, key: str, unit: bool) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            raise self.fail(key, f"must be a list of 3 numbers, got {value!r}")
        vec = np.array([self.number(v, f"{key}[{i}]") for i, v in enumerate(value)])
        if unit:
            norm = float(np.linalg.norm(vec))
            if norm < 1e-12:
                raise self.fail(key, "must not be the zero vector")
            vec = vec / norm
        return (float(vec[0]), float(vec[1]), float(vec[2]))


def resolve_machine_path(name_or_path: str | Path | None) -> Path:
    """A machine file path from a path or the name of a bundled machine."""
    if name_or_path is None:
        name_or_path = DEFAULT_MACHINE
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    for folder in (MACHINES_DIR, PACKAGED_MACHINES_DIR):
        candidate = folder / f"{name_or_path}.yaml"
        if candidate.exists():
            return candidate
    names = ", ".join(bundled_machine_names()) or "none"
    raise FircncError(f"no machine file or bundled machine of that name (bundled: {names})", where=str(name_or_path))


def bundled_machine_names() -> list[str]:
    """Names of the machines shipped in ``machines/``."""
    for folder in (MACHINES_DIR, PACKAGED_MACHINES_DIR):
        if folder.is_dir():
            return sorted(p.stem for p in folder.glob("*.yaml"))
    return []


def load_machine(name_or_path: str | Path | None = None) -> Machine:
    """Read and check a machine file (a path, or a bundled machine's name)."""
    import yaml

    path = resolve_machine_path(name_or_path)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FircncError("machine file not found", where=where) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FircncError(f"cannot read machine file: {exc}", where=where) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise FircncError(f"not valid YAML: {getattr(exc, 'problem', exc)}", where=where, line=line) from None
    return machine_from_dict(data, where=where)


def machine_from_dict(data: Any, where: str = "<machine>") -> Machine:
    """Build a :class:`Machine` from the parsed YAML mapping (user units)."""
    r = _Reader(where)
    if not isinstance(data, dict):  # a G-code program or any text given as -m: not a machine at all
        raise FircncError(f"not a machine file: its YAML is a {type(data).__name__}, not a mapping of name, "
                          "chains, tool_axis, joints and controller", where=where)
    top = r.mapping(data, "", {"name", "description", "chains", "tool_axis", "joints", "controller"},
                    {"name", "chains", "tool_axis", "joints"})
    chains = r.mapping(top["chains"], "chains", {"tool", "workpiece"}, {"tool", "workpiece"})
    joints: list[Joint] = []
    for chain_name in ("tool", "workpiece"):
        entries = chains[chain_name] or []
        if not isinstance(entries, list):
            raise r.fail(f"chains.{chain_name}", "must be a list of joints")
        for i, entry in enumerate(entries):
            key = f"chains.{chain_name}[{i}]"
            e = r.mapping(entry, key, {"joint", "type", "axis", "origin"}, {"joint", "type", "axis"})
            name = e["joint"]
            if not isinstance(name, str) or not name:
                raise r.fail(f"{key}.joint", f"must be a joint name, got {name!r}")
            if name in (j.name for j in joints):
                raise r.fail(f"{key}.joint", f"joint {name!r} appears twice")
            if e["type"] not in ("linear", "rotary"):
                raise r.fail(f"{key}.type", f"must be 'linear' or 'rotary', got {e['type']!r}")
            if e["type"] == "linear" and "origin" in e:
                raise r.fail(f"{key}.origin", "only a rotary joint has an origin")
            origin = r.vector(e.get("origin", [0, 0, 0]), f"{key}.origin", unit=False)
            joints.append(Joint(name, e["type"], r.vector(e["axis"], f"{key}.axis", unit=True), origin, chain_name))
    n_linear = sum(not j.is_rotary for j in joints)
    n_rotary = sum(j.is_rotary for j in joints)
    if (n_linear, n_rotary) != (3, 2):
        raise r.fail("chains", f"a 5-axis machine needs 3 linear and 2 rotary joints, got {n_linear} and {n_rotary}")
    linear_axes = np.array([j.axis for j in joints if not j.is_rotary])
    if abs(np.linalg.det(linear_axes)) < 1e-6:
        raise r.fail("chains", "the three linear axes must not be coplanar")
    rotary_axes = [np.array(j.axis) for j in joints if j.is_rotary]
    if np.linalg.norm(np.cross(*rotary_axes)) < 1e-6:
        raise r.fail("chains", "the two rotary axes must not be parallel")

    limits_map = r.mapping(top["joints"], "joints", {j.name for j in joints}, {j.name for j in joints})
    limits = []
    for j in joints:
        key = f"joints.{j.name}"
        lm = r.mapping(limits_map[j.name], key, {"velocity", "acceleration", "jerk", "min", "max"},
                       {"velocity", "acceleration", "jerk"})
        to_internal = 1.0 / j.user_scale
        vel, acc, jerk = (r.number(lm[k], f"{key}.{k}", positive=True) * to_internal
                          for k in ("velocity", "acceleration", "jerk"))
        low = None if lm.get("min") is None else r.number(lm["min"], f"{key}.min") * to_internal
        high = None if lm.get("max") is None else r.number(lm["max"], f"{key}.max") * to_internal
        if (low is None) != (high is None):
            raise r.fail(key, "give both min and max, or neither for an endless axis")
        if low is not None and not low < high:
            raise r.fail(f"{key}.min", "must be below max")
        if low is not None and not low <= 0.0 <= high:
            raise r.fail(key, "the home position 0 must lie inside min..max")
        limits.append(JointLimits(vel, acc, jerk, low, high))

    controller = Controller()
    if top.get("controller") is not None:
        c = r.mapping(top["controller"], "controller",
                      {"servo_rate", "fir", "fir_min_delay", "rapid_fir", "tolerance", "tool_offset"})
        rate = r.number(c.get("servo_rate", controller.servo_rate), "controller.servo_rate", positive=True)
        if rate > MAX_SERVO_RATE:
            raise r.fail("controller.servo_rate", f"must be at most {MAX_SERVO_RATE:,.0f} Hz, got {rate:g}")
        fir = c.get("fir", list(controller.fir_delays))
        auto = fir == "auto"
        if auto:
            delays = controller.fir_delays
        elif not isinstance(fir, list) or not fir:
            raise r.fail("controller.fir", f"must be 'auto' or a list of filter delays in s, got {fir!r}")
        elif len(fir) < 2:
            raise r.fail("controller.fir", f"{ONE_FILTER}, got {fir!r}")
        else:
            delays = tuple(r.number(d, f"controller.fir[{i}]", positive=True) for i, d in enumerate(fir))
        min_delay = r.number(c.get("fir_min_delay", 0.0), "controller.fir_min_delay", minimum=0)
        rapid = c.get("rapid_fir")
        if rapid == "auto":  # never shorter than the machine's own smoothing (its fir, where fixed)
            rapid = matched_rapid_fir(limits, max(min_delay, 2.0 / rate))
            if not auto and len(delays) == len(rapid):
                rapid = tuple(max(a, b) for a, b in zip(rapid, delays))
        elif rapid is not None:
            if not isinstance(rapid, list) or len(rapid) < 2:
                raise r.fail("controller.rapid_fir", f"must be 'auto' or a list of two or more filter delays in s, "
                                                     f"got {rapid!r}")
            rapid = tuple(r.number(d, f"controller.rapid_fir[{i}]", positive=True) for i, d in enumerate(rapid))
        if rapid is not None and len(rapid) != len(delays):  # (auto gives two)
            raise r.fail("controller.rapid_fir", f"must have as many delays as controller.fir ({len(delays)}), "
                                                 f"got {len(rapid)}")
        tol = r.mapping(c.get("tolerance", {}), "controller.tolerance", {"position", "orientation"})
        pos = r.number(tol.get("position", controller.position_tolerance), "controller.tolerance.position", minimum=0)
        ori = r.number(tol.get("orientation", controller.orientation_tolerance), "controller.tolerance.orientation", minimum=0)
        offset = r.number(c.get("tool_offset", controller.tool_offset), "controller.tool_offset", positive=True)
        controller = Controller(rate, delays, pos, ori, offset, auto, min_delay, rapid)

    name = top["name"]
    if not isinstance(name, str):
        raise r.fail("name", f"must be a string, got {name!r}")
    return Machine(
        name=name,
        description=str(top.get("description", "")),
        joints=tuple(joints),
        limits=tuple(limits),
        tool_axis=r.vector(top["tool_axis"], "tool_axis", unit=True),
        controller=controller,
        source=where,
    )

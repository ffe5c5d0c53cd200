"""G-code reader: a 5-axis CAM program -> waypoints (tool tip P, tool axis O) and per-move data.

The dialect is RS274/NGC with the tool-vector extensions of CAM posts (see README, "G-code").
Lines are read as a stream and cut into words by :mod:`fircnc.gcode_words`; here each block's
words act on the modal state (:func:`_apply_motion_block` and the steps it calls), and a move
in rotary angles becomes chords (:mod:`fircnc.rotary_chords`). Every error names the file, line
and word. Units out: mm, s, unit tool vectors in the workpiece frame.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from fircnc.errors import FircncError
from fircnc.gcode_words import read_lines, siemens_mode, strip_comments, tokenize
from fircnc.kinematics import crosses_fold, forward_kinematics
from fircnc.work_planes import CYCLES, about_axis, cycle_steps, euler_zxz, in_plane_rotation, rotation_about_point
from fircnc.machine import Machine
from fircnc.rotary_chords import ROTARY_CHORD_TOLERANCE, ROTARY_RAPID_CHORD_TOLERANCE, rotary_chords, turned_on_pole

INCH = 25.4

# Modal groups of the G codes we accept (RS274/NGC numbering where it exists).
_G_GROUPS = {
    0.0: "motion", 1.0: "motion", 2.0: "motion", 3.0: "motion", 4.0: "non-modal",
    **{code: "motion" for code in CYCLES},  # canned cycles
    17.0: "plane", 18.0: "plane", 19.0: "plane",
    20.0: "units", 21.0: "units",
    40.0: "cutter", 49.0: "tool-length", 43.0: "tool-length", 43.4: "tool-length", 43.5: "tool-length",
    28.0: "non-modal", 30.0: "non-modal", 53.0: "non-modal", 9.0: "exact-stop-block",
    96.0: "spindle-speed", 97.0: "spindle-speed", 54.1: "coordinate", 154.0: "coordinate",
    5.1: "controller-smoothing", 187.0: "controller-smoothing", 5.0: "controller-smoothing",
    8.0: "controller-smoothing",  # Fanuc G05 P10000 (HPCC), G08 P1 (AI look-ahead), Haas G187
    234.0: "tool-length", 254.0: "work-offset", 255.0: "work-offset",  # Haas TCPC, DWO on and off
    # polar coordinates cancelled (G15, a safe-start word), the rotations and working planes and
    # their cancel (G68, G68.2, G53.1, G69), canned-cycle return levels (G98/G99), arc centres (G90.1/G91.1)
    15.0: "polar", 69.0: "rotation", 68.2: "rotation", 68.0: "rotation", 53.1: "tool-axis-control",
    98.0: "cycle-return", 99.0: "cycle-return", 90.1: "arc-centre",
    91.1: "arc-centre", 61.1: "path",
    # Siemens: G70/G71 inch/metric (lengths; feeds stay in mm/min), G700/G710 inch/metric
    # (lengths and feeds), G60 exact stop modal, G641-G645 continuous path with blending
    70.0: "units", 71.0: "units", 700.0: "units", 710.0: "units",
    60.0: "path", **{code: "path" for code in (641.0, 642.0, 643.0, 644.0, 645.0)},
    54.0: "coordinate", 55.0: "coordinate", 56.0: "coordinate", 57.0: "coordinate",
    58.0: "coordinate", 59.0: "coordinate",
    61.0: "path", 64.0: "path",
    80.0: "motion-cancel", 90.0: "distance", 91.0: "distance", 93.0: "feed", 94.0: "feed",
}
_COUNTED_G_CODES = {  # accepted, counted and without effect on the motion fircnc plans
    15.0: "polar-coordinate cancels (G15)",
    96.0: "spindle speed modes (G96/G97)", 97.0: "spindle speed modes (G96/G97)",
    234.0: "TCPC (G234, coordinates are the tool tip either way)",
    254.0: "dynamic work offsets (G254/G255, coordinates in the workpiece frame either way)",
    255.0: "dynamic work offsets (G254/G255, coordinates in the workpiece frame either way)",
}
_G_UNSUPPORTED = {
    92.0: "G92 (coordinate offset) is not supported",
    41.0: "cutter radius compensation (G41/G42) is not supported",
    42.0: "cutter radius compensation (G41/G42) is not supported",
    95.0: "G95 (feed per revolution) is not supported: use G94 (mm/min) or G93",
    **{code: f"G{code:g} (a tapping or boring cycle tied to the spindle) is not supported: post it expanded "
                   f"into G0/G1 moves" for code in (74.0, 76.0, 84.0, 87.0, 88.0)},
}

_IGNORED_LETTERS = {"S", "T", "D", "H"}
_AXIS_LETTERS = ("X", "Y", "Z")
_VECTOR_LETTERS = ("I", "J", "K")
_ROTARY_LETTERS = ("A", "B", "C")
_POSE_LETTERS = _AXIS_LETTERS + _VECTOR_LETTERS + _ROTARY_LETTERS  # the words of a block that move the tool
ARC_CHORD_TOLERANCE = 0.001  # mm: an arc becomes chords whose midpoints are this close to it
FOLD_COUNT = ("moves in rotary angles across the head's fold, where its two solutions meet (WARNING: the "
              "joints follow the tool axis back onto the other solution, not the programmed angles)")
POLE_FLIP_COUNT = ("moves in rotary angles at the pole taken as tool vectors, their free axis's turn "
                   "far slower than the move (WARNING: the joints may go on on the other solution, the tilt through "
                   "0 instead of the free axis turned, not the programmed angles)")
ARC_RADIUS_TOLERANCE = 0.00127  # mm: how far half an R arc's chord may exceed R (LinuxCNC's 0.00005 in)
# a centre-format arc whose end point is off the start's circle is accepted as LinuxCNC accepts it
# (interp_arc.cc, arc_data_ijk, with its compiled defaults): radii up to T apart, or up to 0.1 % of
# the radius while at most 100 T, T = 0.02 sqrt(2) mm in G21 and 0.002 sqrt(2) in in G20 (a post
# rounding to 4 decimals of an inch misses by up to 0.0001 in); it is cut as a spiral between them
ARC_SPIRAL_TOLERANCE_MM = 0.02 * math.sqrt(2.0)
ARC_SPIRAL_TOLERANCE_INCH = 0.002 * math.sqrt(2.0)
ARC_SPIRAL_RELATIVE = 1e-3
# plane (G17, G18, G19) -> the in-plane axes (first, second: CCW from first to second seen from
# the normal's positive side), the normal, and the centre-offset letters of the first two
_ARC_PLANES = {17.0: (0, 1, 2, "I", "J"), 18.0: (2, 0, 1, "K", "I"), 19.0: (1, 2, 0, "J", "K")}


@dataclass(frozen=True)
class Program:
    """Waypoints and per-move data of a program.

    ``tip`` (W,3) mm and ``axis`` (W,3) unit vectors are the W waypoints; ``lines`` (W) the
    program line of each. Per move k (from waypoint k to k+1, W-1 moves): ``feed`` mm/s (nan for
    rapids), ``duration`` s (G93, else nan), ``rapid``, ``position_tolerance`` mm and
    ``orientation_tolerance`` rad at the corner ending the move (nan: the command-line value;
    after G61 the path's, which the bridged free axis near a singularity uses: the corner itself
    stops, ``exact_stop``), ``exact_stop`` at its end, ``dwell`` s after it. ``counts`` tallies what was ignored.
    ``start_joints`` (n_joints; rad, linear joints 0): the rotary angles programmed (A/B/C) on the
    first point, None where it gives a tool vector: the motion starts from them (the free axis
    where the tool axis is singular, and the solution branch).
    """

    source: str
    tip: np.ndarray
    axis: np.ndarray
    lines: np.ndarray
    feed: np.ndarray
    duration: np.ndarray
    rapid: np.ndarray
    position_tolerance: np.ndarray
    orientation_tolerance: np.ndarray
    exact_stop: np.ndarray
    dwell: np.ndarray
    counts: dict = field(default_factory=dict)
    start_joints: np.ndarray | None = None

    @property
    def move_count(self) -> int:
        return len(self.tip) - 1

    @property
    def move_lines(self) -> np.ndarray:
        """Program line of each move (that of its end point)."""
        return self.lines[1:]


_MOVE_FIELDS = ("feed", "duration", "rapid", "position_tolerance", "orientation_tolerance", "exact_stop", "dwell")


def program_slice(program: Program, first: int, stop: int) -> Program:
    """Moves ``[first, stop)`` of a program (waypoints ``first`` .. ``stop``)."""
    return Program(program.source, program.tip[first:stop + 1], program.axis[first:stop + 1],
                   program.lines[first:stop + 1],
                   **{name: getattr(program, name)[first:stop] for name in _MOVE_FIELDS},
                   counts=program.counts if first == 0 else {},
                   start_joints=program.start_joints if first == 0 else None)


def with_moves(program: Program, move: np.ndarray, tip: np.ndarray, axis: np.ndarray, stop_on: np.ndarray,
               duration: np.ndarray, rapid: np.ndarray, counted: tuple[str, int]) -> Program:
    """``program`` with new moves: new move i comes from move ``move[i]`` (its feed, line and
    tolerances) and ends at waypoint i + 1 of ``tip`` (W, mm) and ``axis`` (W, unit; the first
    the program's own start); those in ``stop_on`` keep its exact stop and dwell; ``duration``
    (s, G93) and ``rapid`` per new move. ``counted`` (key, n): n more in ``counts``."""
    counts = dict(program.counts)
    key, n = counted
    counts[key] = counts.get(key, 0) + n
    return replace(program, tip=tip, axis=axis, lines=np.concatenate([program.lines[:1], program.lines[1:][move]]),
                   feed=program.feed[move], duration=duration, rapid=rapid,
                   position_tolerance=program.position_tolerance[move],
                   orientation_tolerance=program.orientation_tolerance[move],
                   exact_stop=program.exact_stop[move] & stop_on, dwell=np.where(stop_on, program.dwell[move], 0.0),
                   counts=counts)


def join_programs(head: Program, tail: Program) -> Program:
    """``head`` then ``tail``, which starts at ``head``'s last waypoint."""
    counts = dict(head.counts)
    for key, value in tail.counts.items():
        counts[key] = counts.get(key, 0) + value
    return Program(head.source, np.concatenate([head.tip, tail.tip[1:]]), np.concatenate([head.axis, tail.axis[1:]]),
                   np.concatenate([head.lines, tail.lines[1:]]),
                   **{name: np.concatenate([getattr(head, name), getattr(tail, name)]) for name in _MOVE_FIELDS},
                   counts=counts, start_joints=head.start_joints)


@dataclass
class _State:
    motion: float | None = None
    plane: float = 17.0
    incremental: bool = False
    scale: float = 1.0  # mm per program unit of length
    feed_scale: float = 1.0  # mm per program unit of feed (per minute): Siemens G70 leaves feeds in mm
    spindle_speed: float | None = None  # rpm, the last S outside a dwell (for a Siemens G4 S)
    absolute_centres: bool = False  # G90.1: arc centres I J K are absolute, not offsets from the start
    inverse_time: bool = False
    feed: float | None = None  # mm/s
    exact: bool = False
    pos_tol: float = math.nan
    ori_tol: float = math.nan
    tip: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # a tilted working plane (G68.2): its origin (mm, workpiece frame) and rotation R, whose
    # columns are its X Y Z axes; coordinates p given in it are the point origin + R p
    frame: tuple[np.ndarray, np.ndarray] | None = None
    axis: np.ndarray | None = None
    rotary: dict = field(default_factory=dict)
    rotary_known: bool = False  # state.rotary are the joints of the last waypoint (programmed, not after I J K)
    started: bool = False
    # before the first waypoint: the linear axes programmed so far, and the positioning blocks held
    # back while X Y Z were not all known (their last line; the rotary angles they gave, rad)
    known_axes: set = field(default_factory=set)
    held_line: int | None = None
    held_joints: np.ndarray | None = None
    retract_to_initial: bool = True  # G98 (back to the level the cycles began at) or G99 (to R)
    cycle: dict = field(default_factory=dict)  # a canned cycle's sticky words: R Z Q P (plane mm, s)


def _word_incremental(word: tuple[float, str], state: "_State") -> bool:
    """Whether a coordinate word counts from the last point: G91, unless the word says AC/DC
    (absolute) or IC (incremental) itself (Siemens ``X=IC(5)``)."""
    mode = siemens_mode(word[1])
    return state.incremental if mode is None else mode == "IC"


class _Builder:
    """Collects waypoints and per-move data as blocks are read."""

    def __init__(self) -> None:
        self.tip: list[np.ndarray] = []
        self.axis: list[np.ndarray] = []
        self.lines: list[int] = []
        self.start_joints: np.ndarray | None = None  # programmed rotary angles of the first point
        self.move: dict[str, list] = {k: [] for k in
                                      ("feed", "duration", "rapid", "pos_tol", "ori_tol", "exact", "dwell")}

    def stop_here(self, dwell: float = 0.0) -> None:
        if self.move["exact"]:
            self.move["exact"][-1] = True
            self.move["dwell"][-1] += dwell

    def add(self, tip: np.ndarray, axis: np.ndarray, line: int, feed: float, duration: float,
            rapid: bool, state: _State, joints: np.ndarray | None = None) -> bool:
        """Add a waypoint (False: the same pose as the last, dropped); ``joints``: its programmed
        rotary angles (rad), kept for the program's first point (also given again there)."""
        same = bool(self.tip) and float(np.abs(tip - self.tip[-1]).max()) <= 1e-9 \
            and float(np.dot(axis, self.axis[-1])) > 1.0 - 1e-15
        if joints is not None and (not self.tip or (same and len(self.tip) == 1)):
            self.start_joints = joints
        if same:
            return False
        if self.tip:
            self.move["feed"].append(feed)
            self.move["duration"].append(duration)
            self.move["rapid"].append(rapid)
            self.move["pos_tol"].append(state.pos_tol)
            self.move["ori_tol"].append(state.ori_tol)
            self.move["exact"].append(state.exact)
            self.move["dwell"].append(0.0)
        self.tip.append(tip.copy())
        self.axis.append(axis.copy())
        self.lines.append(line)
        return True

    def take(self, moves: int, where: str, counts: Counter) -> Program:
        """The first ``moves`` moves as a :class:`Program`; their end waypoint stays as the first."""
        m = {k: np.array(v[:moves]) for k, v in self.move.items()}
        program = Program(
            source=where, tip=np.array(self.tip[:moves + 1]), axis=np.array(self.axis[:moves + 1]),
            lines=np.array(self.lines[:moves + 1]), feed=m["feed"].astype(float),
            duration=m["duration"].astype(float), rapid=m["rapid"].astype(bool),
            position_tolerance=m["pos_tol"].astype(float), orientation_tolerance=m["ori_tol"].astype(float),
            exact_stop=m["exact"].astype(bool), dwell=m["dwell"].astype(float), counts=dict(counts),
            start_joints=self.start_joints)
        self.start_joints = None  # the next piece starts where this one ends
        del self.tip[:moves], self.axis[:moves], self.lines[:moves]
        for values in self.move.values():
            del values[:moves]
        return program


def parse_program(path: str | Path, machine: Machine, lines: Iterable[tuple[int, str]] | None = None) -> Program:
    """Read a whole program into a :class:`Program`; ``lines`` overrides reading ``path``.

    A/B/C words are joint positions (deg) of the machine's rotary axes of those names, turned
    into a tool vector by forward kinematics; I/J/K (or A3=/B3=/C3=) are tool vectors.
    """
    pieces = iter_program(path, machine, lines)
    program = next(pieces)
    for piece in pieces:
        program = join_programs(program, piece)
    return program


def iter_program(path: str | Path, machine: Machine, lines: Iterable[tuple[int, str]] | None = None,
                 piece_moves: int = 4096) -> Iterator[Program]:
    """Read a program as consecutive pieces of about ``piece_moves`` moves, each starting at the
    last waypoint of the one before (see :func:`join_programs`): memory bounded by the piece."""
    where = str(path)
    state = _State()
    home_tip, home_axis = forward_kinematics(machine, np.zeros((1, len(machine.joints))))
    state.axis = home_axis[0]
    rotary_names = {j.name.upper(): i for i, j in enumerate(machine.joints) if j.is_rotary}
    state.rotary = {name: 0.0 for name in rotary_names}
    counts: Counter = Counter()
    out = _Builder()
    source = iter(read_lines(Path(path)) if lines is None else lines)
    yielded = False
    for number, raw in source:
        text = raw.strip()
        if not text or text.startswith("%"):
            continue
        if text.startswith("/"):
            counts["block-delete lines skipped"] += 1
            continue
        block = strip_comments(text, where, number)
        if not block:
            continue
        words = tokenize(block, where, number)
        if _apply_block(words, state, out, machine, rotary_names, counts, where, number):
            after = sum(1 for _, rest in source if rest.strip() and rest.strip()[0] not in "%(;")
            if after:
                counts["blocks after the program end (M2/M30) ignored"] += after
            break
        # the last move stays behind: a later dwell or exact stop may still amend it
        if len(out.move["feed"]) > piece_moves:
            yield out.take(len(out.move["feed"]) - 1, where, counts)
            counts = Counter()
            yielded = True
    _start_held(state, out)
    if not yielded and len(out.tip) < 2:
        raise FircncError("no motion: the program needs at least two distinct positions (its first programmed "
                          "point is where the motion starts)", where, out.lines[0] if out.lines else None)
    if len(out.tip) >= 2:
        yield out.take(len(out.move["feed"]), where, counts)


def _end_point(values: dict[str, tuple[float, str]], state: _State) -> np.ndarray:
    """The tool tip (mm) a motion block ends at: X Y Z absolute (G90) or incremental (G91)."""
    tip = _to_plane(state, state.tip)
    for i, letter in enumerate(_AXIS_LETTERS):
        if letter in values:
            v = values[letter][0] * state.scale
            tip[i] = tip[i] + v if _word_incremental(values[letter], state) else v
    return _from_plane(state, tip)


def _to_plane(state: _State, points: np.ndarray) -> np.ndarray:
    """Workpiece-frame points (mm; (3,) or (N, 3)) in the tilted working plane's coordinates."""
    if state.frame is None:
        return points.copy()
    origin, rotation = state.frame
    return (points - origin) @ rotation


def _from_plane(state: _State, points: np.ndarray) -> np.ndarray:
    """Points in the tilted working plane's coordinates back in the workpiece frame."""
    if state.frame is None:
        return points
    origin, rotation = state.frame
    return origin + points @ rotation.T


def _feed_of(state: _State, word: str, fail) -> tuple[float, float]:
    """(feed mm/s, nan) under G94, (nan, duration s) under G93, for a feed move starting at ``word``."""
    if state.feed is None:
        if state.inverse_time:
            raise fail(f"{word}: G93 inverse time needs F on every feed move")
        raise fail(f"{word}: no feed: give F (mm/min) before or on the first feed move")
    return (math.nan, 60.0 / state.feed) if state.inverse_time else (state.feed, math.nan)


def arc_radii_differ(r0: float, r1: float, inch: bool = False) -> bool:
    """Whether a centre-format arc from a start at radius ``r0`` to an end at ``r1`` (mm) is
    refused, as LinuxCNC refuses it: the radii more than 100 T apart, or more than T and 0.1 %
    of the larger radius, T = ``ARC_SPIRAL_TOLERANCE_MM`` mm (``ARC_SPIRAL_TOLERANCE_INCH`` in
    where the program is in inches)."""
    tolerance = ARC_SPIRAL_TOLERANCE_INCH * INCH if inch else ARC_SPIRAL_TOLERANCE_MM
    mismatch = abs(r1 - r0)
    return mismatch > 100.0 * tolerance or (mismatch > ARC_SPIRAL_RELATIVE * max(r0, r1) and mismatch > tolerance)


def arc_points(start: np.ndarray, end: np.ndarray, center: np.ndarray, clockwise: bool, plane: float,
               chord_tolerance: float = ARC_CHORD_TOLERANCE) -> np.ndarray:
    """Chord end points (n, 3, mm) of the arc from ``start`` to ``end`` about ``center`` (its
    in-plane coordinates count) in ``plane`` (17, 18, 19), clockwise (G2) or not (G3), seen
    from the positive side of the plane's normal; start == end is a full circle. The radius
    goes linearly from the start's to the end's and the normal axis linearly (a helix), so
    the last point is ``end`` exactly; each chord's midpoint is within ``chord_tolerance`` mm
    of the arc (sagitta r (1 - cos(step / 2)))."""
    a, b, _, _, _ = _ARC_PLANES[plane]
    u0, u1 = start[[a, b]] - center[[a, b]], end[[a, b]] - center[[a, b]]
    r0, r1 = float(np.hypot(*u0)), float(np.hypot(*u1))
    angle0, angle1 = math.atan2(u0[1], u0[0]), math.atan2(u1[1], u1[0])
    if clockwise:
        sweep = -((angle0 - angle1) % (2 * math.pi))
    else:
        sweep = (angle1 - angle0) % (2 * math.pi)
    if abs(sweep) < 1e-12:
        sweep = -2 * math.pi if clockwise else 2 * math.pi
    radius = max(r0, r1)
    step = 2 * math.acos(max(1.0 - chord_tolerance / radius, -1.0)) if radius > chord_tolerance else math.pi
    n = max(1, math.ceil(abs(sweep) / max(step, 1e-9)))
    f = np.arange(1, n + 1) / n
    angle = angle0 + sweep * f
    r = r0 + (r1 - r0) * f
    points = start + f[:, None] * (end - start)  # the normal axis (and, at f = 1, the whole end point)
    points[:, a] = center[a] + r * np.cos(angle)
    points[:, b] = center[b] + r * np.sin(angle)
    points[-1] = end
    return points


def _apply_arc(values: dict[str, tuple[float, str]], state: _State, out: _Builder, counts: Counter, fail,
               line: int, dwell: bool) -> None:
    """A G2/G3 block: the arc as chords (:func:`arc_points`), at the feed, the tool axis kept."""
    clockwise = state.motion == 2.0
    code = "G2" if clockwise else "G3"
    a, b, normal, first, second = _ARC_PLANES[state.plane]
    given = [k for k in values if k in _AXIS_LETTERS + _VECTOR_LETTERS + ("R",)]
    if not given:
        return
    if dwell:
        raise fail("G4: a dwell block must not also move")
    if any(k in values for k in _ROTARY_LETTERS):
        raise fail(f"{code}: an arc keeps the tool axis: give rotary angles on a G1 move")
    off_plane = "IJK"[normal]
    if off_plane in values:
        raise fail(f"{values[off_plane][1]}: {code} in G{state.plane:g} takes {first} and {second} "
                   f"as the centre, not {off_plane}")
    start, end = _to_plane(state, state.tip), _to_plane(state, _end_point(values, state))  # (a tilted plane's)
    feed, duration = _feed_of(state, values[given[0]][1], fail)
    center = start.copy()
    if "R" in values:
        if first in values or second in values:
            raise fail(f"{values['R'][1]}: give the arc's centre as {first} {second} or its radius as R, not both")
        r_value, r_text = values["R"]
        radius = abs(r_value) * state.scale
        chord = end[[a, b]] - start[[a, b]]
        d = float(np.hypot(*chord))
        if d < 1e-9:
            raise fail(f"{r_text}: an R arc cannot be a full circle: give the centre as {first} {second}")
        if d / 2 - radius > ARC_RADIUS_TOLERANCE:
            raise fail(f"{r_text}: radius {radius:g} mm is too small for an end point {d:g} mm away")
        h = math.sqrt(max(radius * radius - d * d / 4, 0.0))
        # the centre left of the chord for G3 with R > 0 (at most half a turn), right for G2
        left = np.array([-chord[1], chord[0]]) / d
        side = (1.0 if not clockwise else -1.0) * (1.0 if r_value > 0 else -1.0)
        mid = 0.5 * (start[[a, b]] + end[[a, b]]) + side * h * left
        center[a], center[b] = mid
    else:
        if first not in values and second not in values:
            raise fail(f"{values[given[0]][1]}: {code} needs the centre ({first} {second}) or the radius (R)")
        for axis_index, letter in ((a, first), (b, second)):
            if letter in values:
                offset = values[letter][0] * state.scale
                center[axis_index] = offset if state.absolute_centres else center[axis_index] + offset
        r0 = float(np.hypot(*(start[[a, b]] - center[[a, b]])))
        r1 = float(np.hypot(*(end[[a, b]] - center[[a, b]])))
        if r0 < 1e-9:
            raise fail(f"{code}: the centre is the start point")
        if arc_radii_differ(r0, r1, inch=state.scale == INCH):
            raise fail(f"{code}: the end point is not on the arc (radius {r0:.4f} mm at the start, "
                       f"{r1:.4f} mm at the end)")
    points = _from_plane(state, arc_points(start, end, center, clockwise, state.plane))
    start = state.tip
    lengths = np.linalg.norm(np.diff(np.vstack([start, points]), axis=0), axis=1)
    share = lengths / max(float(lengths.sum()), 1e-300)
    for point, part in zip(points, share):
        out.add(point, state.axis, line, feed, duration * part, False, state)
    counts["arcs (G2/G3) as chords"] += 1
    _end_move(state, points[-1], state.axis)


def _end_move(state: _State, tip: np.ndarray, axis: np.ndarray) -> None:
    """After a move: the machine is at ``tip``, ``axis``; a G93 feed holds for one block only."""
    if state.inverse_time:
        state.feed = None
    state.tip = tip
    state.axis = axis


SIEMENS_DWELL_COUNT = "dwells given as G4 F (Siemens: F is the time in s there; the feed stays)"
SIEMENS_TURNS_COUNT = "dwells given as G4 S (Siemens: spindle revolutions at the S programmed before)"
MS_LIKE_DWELL = 10.0  # s: a dwell this long written as a whole number is likely a Fanuc P in ms
MS_LIKE_COUNT = ("dwells P of 10 s or more without a decimal point (WARNING: read in s, as LinuxCNC; a Fanuc "
                 "P counts ms)")


def _count_millisecond_like(value: float, text: str, counts: Counter) -> None:
    """Count a dwell P that reads like a Fanuc millisecond count (P500): long and without a point."""
    if value >= MS_LIKE_DWELL and "." not in text:
        counts[MS_LIKE_COUNT] += 1


def _apply_cycle(values: dict[str, tuple[float, str]], state: _State, out: _Builder, counts: Counter, fail,
                 line: int, word: str | None) -> None:
    """A canned cycle's block (G81 drill, G82 with a dwell, G83 peck, G73 chip-break, G85 and G89
    bore out at the feed, G86 as G82) expanded into moves as RS274NGC does, in G17 (in a tilted
    plane, its own): at rapid up to R where below it, over to X Y, down to R; the cycle's feeds
    down to Z (every bottom an exact stop, so the depth is reached, not blended); back out to R
    (G99) or to the level the cycles began at (G98, where above R). R Z Q P stay in force for
    the next holes (P in s, as G4's); a block without X Y Z R drills nothing."""
    code = state.motion
    name = f"G{code:g}"
    for letter in ("R", "Z", "Q", "P"):
        if letter in values:
            value, text = values[letter]
            if letter == "Q" and value <= 0:
                raise fail(f"{text}: the peck Q must be positive")
            if letter == "P" and value < 0:
                raise fail(f"{text}: the dwell P must not be negative")
            state.cycle[letter] = value if letter == "P" else value * state.scale
            if letter == "P":
                _count_millisecond_like(value, text, counts)
    if not any(k in values for k in _AXIS_LETTERS + ("R",)):
        return
    where = word or name
    if state.plane != 17.0:
        raise fail(f"{where}: canned cycles are read in G17 (XY) only")
    if state.incremental:
        raise fail(f"{where}: canned cycles in G91 are not read (post them in G90)")
    if any(k in values for k in _VECTOR_LETTERS + _ROTARY_LETTERS):
        raise fail(f"{where}: a canned cycle keeps the tool axis: turn it on a G0/G1 block")
    if state.known_axes != set(_AXIS_LETTERS) and not out.tip:
        raise fail(f"{where}: a canned cycle needs X Y Z known: position the tool first")
    missing = [k for k in ("R", "Z") + (("Q",) if code in (73.0, 83.0) else ()) if k not in state.cycle]
    if missing:
        raise fail(f"{where}: {name} needs {' '.join(missing)}")
    if state.inverse_time or state.feed is None:
        raise fail(f"{where}: {name} needs a G94 feed (F, mm/min)")
    _start_held(state, out)
    here = _to_plane(state, state.tip)
    hole = here.copy()
    for i, letter in enumerate(("X", "Y")):
        if letter in values:
            hole[i] = values[letter][0] * state.scale
    r, bottom = state.cycle["R"], state.cycle["Z"]
    if bottom > r:
        raise fail(f"{where}: the hole's bottom Z{bottom / state.scale:g} lies above its R{r / state.scale:g}")
    clear = max(state.cycle["initial"], r) if state.retract_to_initial else r

    def to(z: float, rapid: bool, at: np.ndarray | None = None) -> None:
        point = (hole if at is None else at).copy()
        point[2] = z
        tip = _from_plane(state, point)
        out.add(tip, state.axis, line, math.nan if rapid else state.feed, math.nan, rapid, state)
        _end_move(state, tip, state.axis)

    if here[2] < r:
        to(r, True, here)
    to(max(here[2], r), True)
    for step in cycle_steps(code, r, bottom, clear, state.cycle.get("Q", 0.0), state.cycle.get("P", 0.0)):
        to(step.z, step.rapid)
        if step.stop:
            out.stop_here(step.dwell)
    counts[f"holes by canned cycles ({name}) as moves"] += 1


def _tilted_plane(values: dict[str, tuple[float, str]], state: _State, word: str, fail) -> None:
    """G68.2 X Y Z I J K (Fanuc, Haas; P0: Euler angles, the default): the working plane with
    its origin at X Y Z (absolute, workpiece frame) turned by the Euler angles I J K (deg, see
    :func:`euler_zxz`); the block's words are the plane's, not a move."""
    if "P" in values and values["P"][0] != 0:
        raise fail(f"{values['P'][1]}: only Euler angles (G68.2 P0) are read, not the other ways to give the plane")
    values.pop("P", None)
    extra = [values[k][1] for k in values if k in _ROTARY_LETTERS + ("Q", "R")]
    if extra:
        raise fail(f"{extra[0]}: G68.2 takes X Y Z (origin) and I J K (Euler angles, deg) only")
    origin = np.array([values.pop(k)[0] * state.scale if k in values else 0.0 for k in _AXIS_LETTERS])
    angles = [values.pop(k)[0] if k in values else 0.0 for k in _VECTOR_LETTERS]
    state.frame = (origin, euler_zxz(*angles))


def _swivel_plane(call: str, state: _State, fail) -> tuple[np.ndarray, np.ndarray] | None:
    """Siemens CYCLE800(_FR, _TC, _ST, _MODE, _X0, _Y0, _Z0, _A, _B, _C, _X1, _Y1, _Z1, ...), axis by
    axis (_MODE 0-63): the frame moved to X0 Y0 Z0, turned about the axes that _MODE's bit pairs
    1-0, 3-2, 5-4 name (01 X, 10 Y, 11 Z) by A, then B, then C (deg, each about the axes the last
    turn left), then moved by X1 Y1 Z1 in it; None (deselected) for CYCLE800() or _TC "0". The
    retract and direction words (_FR, _DIR, ...) are the controller's: fircnc turns the tool in place."""
    inner = call[call.index("(") + 1:call.rindex(")")] if "(" in call else ""
    args = [a.strip() for a in inner.split(",")] if inner.strip() else []
    if not args or (len(args) > 1 and args[1].strip('"') == "0"):
        return None

    def number(index: int, default: float = 0.0) -> float:
        if index >= len(args) or args[index] == "":
            return default
        try:
            return float(args[index])
        except ValueError:
            raise fail(f"{call}: argument {index + 1} ({args[index]!r}) is not a number") from None

    mode = int(number(3, -1.0))
    if not 0 <= mode < 64:
        raise fail(f"{call}: only axis-by-axis swivelling (_MODE 0-63) is read, not solid or projection angles "
                   f"or rotary axes given directly (_MODE {mode})")
    codes = [(mode >> shift) & 3 for shift in (0, 2, 4)]
    if 0 in codes:
        raise fail(f"{call}: _MODE {mode} does not name an axis for each of A, B, C")
    rotation = np.eye(3)
    for code, index in zip(codes, (7, 8, 9)):
        rotation = rotation @ about_axis(code - 1, number(index))
    reference = np.array([number(i) for i in (4, 5, 6)]) * state.scale
    shift = np.array([number(i) for i in (10, 11, 12)]) * state.scale
    return reference + rotation @ shift, rotation


def _plane_rotation(values: dict[str, tuple[float, str]], state: _State, word: str, fail) -> None:
    """G68 (Fanuc): coordinates rotated by R (deg, counter-clockwise seen from the plane's normal)
    about the point given by the plane's two axis words (absolute, workpiece frame; omitted: 0),
    in the plane of G17/G18/G19; kept as a working plane (:func:`_tilted_plane`) until G69."""
    if "R" not in values:
        raise fail(f"{word}: G68 needs its angle R (deg)")
    if state.incremental:
        raise fail(f"{word}: G68 in G91 is not read (give the centre and angle absolute)")
    a, b, normal, _, _ = _ARC_PLANES[state.plane]
    extra = [values[k][1] for k in values if k in _VECTOR_LETTERS + _ROTARY_LETTERS + ("P", "Q")
             or k == _AXIS_LETTERS[normal]]
    if extra:
        raise fail(f"{extra[0]}: G68 in G{state.plane:g} takes {_AXIS_LETTERS[a]} {_AXIS_LETTERS[b]} (centre) "
                   f"and R (angle) only")
    centre = np.zeros(3)
    for index in (a, b):
        if _AXIS_LETTERS[index] in values:
            centre[index] = values.pop(_AXIS_LETTERS[index])[0] * state.scale
    state.frame = rotation_about_point(in_plane_rotation(a, b, values.pop("R")[0]), centre)


def _turn_onto_plane(state: _State, out: _Builder, line: int) -> None:
    """The tool onto the working plane's Z (G53.1, CYCLE800): the rotary axes turn at rapid, the
    tip stays; a turn in place where the motion has begun."""
    _start_held(state, out)
    axis = state.frame[1][:, 2].copy()
    if out.tip:
        out.add(state.tip, axis, line, math.nan, math.nan, True, state)
    state.axis = axis
    state.rotary_known = False


def _start_held(state: _State, out: _Builder) -> None:
    """Where positioning blocks were held back before X Y Z were all known (a post's `G0 A0 C0`,
    then `X30 Y0`, then `G43 Z20`), the motion starts where they left the tool: one waypoint there,
    with the rotary angles they gave, instead of a move from an origin the program never named."""
    if state.held_line is not None and not out.tip:
        out.add(state.tip, state.axis, state.held_line, math.nan, math.nan, True, state, state.held_joints)
    state.held_line = None


_STOP_CODES = (0.0, 1.0, 2.0, 30.0, 99.0)  # M0/M1 program stop, M2/M30 program end, M99 (a main program's
# return to its start, to run again: this run ends there)
_SUBPROGRAM_CALLS = (97.0, 98.0, 198.0)


def _apply_block(words: list[tuple[str, float, str]], state: _State, out: _Builder, machine: Machine,
                 rotary_names: dict[str, int], counts: Counter, where: str, line: int) -> bool:
    """Apply one block to the modal state; add a waypoint for a motion. True at program end.

    Stops and the program end act after the block's motion (RS274NGC's order of execution:
    `G1 X10 M30` moves to X10, then ends; `G1 Y10 M0` stops at Y10)."""
    stops = [code for letter, code, _ in words if letter == "M" and code in _STOP_CODES]
    _apply_motion_block([w for w in words if not (w[0] == "M" and w[1] in _STOP_CODES)], state, out, machine,
                        rotary_names, counts, where, line)
    for code in stops:
        if code == 99.0:
            counts["M99 taken as the program end (a main program's M99 runs it again)"] += 1
        if code in (2.0, 30.0, 99.0):
            return True
        out.stop_here()
        counts["program stops (M0/M1)"] += 1
    return False


@dataclass
class _Block:
    """One block's words by kind: its G codes (and each modal group's word), M codes, a Siemens
    CYCLE800(...) call, and the valued words (letter: value and text), which the steps of
    :func:`_apply_motion_block` take out as they use them."""

    groups: dict[str, str] = field(default_factory=dict)
    values: dict[str, tuple[float, str]] = field(default_factory=dict)
    swivel: str | None = None
    spindle: tuple[float, str] | None = None  # its S word (the spindle speed, or a Siemens G4 S's turns)
    g_codes: list[float] = field(default_factory=list)
    m_codes: list[float] = field(default_factory=list)

    def gives(self, letters: tuple[str, ...]) -> bool:
        """Whether the block gives any of the words ``letters``."""
        return any(k in self.values for k in letters)


def _apply_motion_block(words: list[tuple[str, float, str]], state: _State, out: _Builder, machine: Machine,
                        rotary_names: dict[str, int], counts: Counter, where: str, line: int) -> None:
    """Apply one block without its stops to the modal state; add a waypoint for a motion: its
    words sorted, its modal codes and feed applied, then whichever it is of a block without a
    path of its own (a plane, a home return, a dwell...), a canned cycle, an arc or a line."""
    def fail(message: str) -> FircncError:
        return FircncError(message, where, line)

    block = _read_block(words, rotary_names, counts, fail)
    _apply_modal_codes(block, state, counts, fail)
    if _apply_pathless(block, state, out, counts, fail, line):
        return
    values = block.values
    if state.motion in CYCLES:
        _apply_cycle(values, state, out, counts, fail, line, block.groups.get("motion"))
    elif state.motion in (2.0, 3.0):
        if block.gives(_AXIS_LETTERS + ("I", "J", "K", "R")):  # (a full circle gives no X Y Z)
            _start_held(state, out)
        _apply_arc(values, state, out, counts, fail, line, 4.0 in block.g_codes)
    else:
        _apply_line(block, state, out, machine, rotary_names, counts, fail, line)


def _read_block(words: list[tuple[str, float, str]], rotary_names: dict[str, int], counts: Counter,
                fail: Callable[[str], FircncError]) -> _Block:
    """The block's words sorted (:class:`_Block`); words without effect counted, unknown or
    repeated ones refused."""
    block = _Block()
    values = block.values
    for letter, value, original in words:
        if letter == "N":
            continue
        if letter == "O":
            counts["program numbers (O) ignored"] += 1
            continue
        if letter == "KEYWORD":
            counts[f"{original} (controller transformation or smoothing) ignored"] += 1
            continue
        if letter == "CYCLE800":
            block.swivel = original
            continue
        if letter == "G":
            code = round(value, 1)
            if code in _G_UNSUPPORTED:
                raise fail(f"{original}: {_G_UNSUPPORTED[code]}")
            if code not in _G_GROUPS:
                raise fail(f"{original}: unknown or unsupported G code")
            group = _G_GROUPS[code]
            if group in block.groups:
                raise fail(f"{original}: {block.groups[group]} and {original} are in the same modal group")
            block.groups[group] = original
            block.g_codes.append(code)
        elif letter == "M":
            block.m_codes.append(value)
        elif letter in _IGNORED_LETTERS:
            counts[f"{letter} words ignored"] += 1
            if letter == "S":
                block.spindle = (value, original)
        elif letter in "XYZIJKABCFPQRE":
            if letter in values:
                raise fail(f"{original}: {letter} appears twice in the block")
            if letter in _ROTARY_LETTERS and letter not in rotary_names:
                names = ", ".join(sorted(rotary_names))
                raise fail(f"{original}: the machine has no rotary axis {letter} (its rotary axes: {names})")
            values[letter] = (value, original)
        else:
            raise fail(f"{original}: unknown word {letter}")
    return block


def _apply_modal_codes(block: _Block, state: _State, counts: Counter, fail: Callable[[str], FircncError]) -> None:
    """The block's G codes (in their order), M codes and feed applied to the modal state."""
    values, groups = block.values, block.groups
    for code in block.g_codes:
        if code in (0.0, 1.0, 2.0, 3.0) + CYCLES:
            if code in CYCLES and state.motion not in CYCLES:
                state.cycle = {"initial": float(_to_plane(state, state.tip)[2])}  # the level G98 goes back to
            state.motion = code
        elif code in (98.0, 99.0):
            state.retract_to_initial = code == 98.0
        elif code in _ARC_PLANES:
            state.plane = code
        elif code == 80.0:
            state.motion = None
        elif code in (20.0, 21.0, 70.0, 71.0, 700.0, 710.0):
            state.scale = INCH if code in (20.0, 70.0, 700.0) else 1.0
            state.feed_scale = state.scale if code != 70.0 else 1.0
        elif code in (90.0, 91.0):
            state.incremental = code == 91.0
        elif code in (93.0, 94.0):
            state.inverse_time = code == 93.0
            state.feed = None
        elif code in (61.0, 61.1, 60.0):
            state.exact = True
        elif code in (90.1, 91.1):
            state.absolute_centres = code == 90.1
        elif code == 69.0:
            counts["G69 cancels of a rotation or tilted plane" if state.frame is not None
                   else "G69 cancels without a tilted plane ignored"] += 1
            state.frame = None
        elif code in (68.0, 68.2) and state.frame is not None:
            raise fail(f"{groups['rotation']}: a rotation or tilted plane is already active: cancel it with G69 first")
        elif code == 68.2:
            _tilted_plane(values, state, groups["rotation"], fail)
            counts["tilted planes (G68.2)"] += 1
        elif code == 68.0:
            _plane_rotation(values, state, groups["rotation"], fail)
            counts["coordinate rotations (G68)"] += 1
        elif code in _COUNTED_G_CODES:
            counts[f"{_COUNTED_G_CODES[code]} ignored"] += 1
        elif 641.0 <= code <= 645.0:  # Siemens blending (G641-G645): the tolerances in force
            state.exact = False
            counts[f"G{int(code)} taken as G64 (the blend within the tolerances in force)"] += 1
        elif code == 64.0:
            _blend_tolerances(values, state, fail)
    calls = [code for code in block.m_codes if code in _SUBPROGRAM_CALLS]
    if calls:
        raise fail(f"M{calls[0]:g}: subprogram calls (M97/M98/M198) are not followed: post the program with its "
                   f"subprograms expanded")
    if block.m_codes:
        counts["M codes ignored"] += len(block.m_codes)
    if block.spindle is not None and 4.0 not in block.g_codes:
        state.spindle_speed = block.spindle[0]
    if 4.0 in block.g_codes and "F" in values and "P" not in values and "X" not in values:
        values["P"] = values.pop("F")  # Siemens G4 F2.5: F is the dwell (s) there, the feed stays
        counts[SIEMENS_DWELL_COUNT] += 1
    if "F" in values:
        f_value, f_text = values.pop("F")
        if f_value <= 0:
            raise fail(f"{f_text}: the feed must be positive")
        state.feed = f_value if state.inverse_time else f_value * state.feed_scale / 60.0


def _blend_tolerances(values: dict[str, tuple[float, str]], state: _State, fail: Callable[[str], FircncError]) -> None:
    """G64: blending, with the block's P (position tolerance, program units) and Q (orientation
    tolerance, rad) in force until the next G64 or G61; without them the command line's."""
    state.exact = False
    state.pos_tol = math.nan
    state.ori_tol = math.nan
    if "P" in values:
        tol = values.pop("P")
        if tol[0] < 0:
            raise fail(f"{tol[1]}: the position tolerance must not be negative")
        state.pos_tol = tol[0] * state.scale
    if "Q" in values:
        tol = values.pop("Q")
        if tol[0] < 0:
            raise fail(f"{tol[1]}: the orientation tolerance (rad) must not be negative")
        state.ori_tol = tol[0]


def _apply_pathless(block: _Block, state: _State, out: _Builder, counts: Counter,
                    fail: Callable[[str], FircncError], line: int) -> bool:
    """The parts of a block that have no path of their own: a swivel plane (CYCLE800) or the
    tool turned onto a tilted plane (G53.1), a home return or machine-coordinate move (stopped
    there), the controller's smoothing codes, a dwell; and the words left that belong with a
    motion mode not in force. True where the block is done (nothing more moves)."""
    values, groups, g_codes = block.values, block.groups, block.g_codes
    if block.swivel is not None:
        if block.gives(_POSE_LETTERS) or g_codes:
            raise fail(f"{block.swivel}: a CYCLE800 block takes nothing else")
        state.frame = _swivel_plane(block.swivel, state, fail)
        if state.frame is None:
            counts["swivel planes deselected (CYCLE800)"] += 1
            return True
        counts["swivel planes (CYCLE800), the tool turned onto each"] += 1
        _turn_onto_plane(state, out, line)
        return True
    if 53.1 in g_codes:
        if state.frame is None:
            raise fail(f"{groups['tool-axis-control']}: G53.1 turns the tool onto a tilted working plane: "
                       f"give one with G68.2 first")
        if block.gives(_POSE_LETTERS):
            raise fail(f"{groups['tool-axis-control']}: a G53.1 block takes no coordinates")
        counts["turns of the tool onto a tilted plane (G53.1)"] += 1
        _turn_onto_plane(state, out, line)
        return True
    if 54.1 in g_codes or 154.0 in g_codes:  # Fanuc G54.1 P / Haas G154 P: a work offset, as G54-G59
        values.pop("P", None)
        counts["extended work offsets (G54.1/G154 P) ignored"] += 1
    if 28.0 in g_codes or 30.0 in g_codes or 53.0 in g_codes:  # home, machine coordinates: not the path
        out.stop_here()
        counts["home returns (G28/G30) ignored: stopped there" if 53.0 not in g_codes
               else "machine-coordinate moves (G53) ignored: stopped there"] += 1
        return True
    smoothing = [code for code in (5.0, 5.1, 8.0, 187.0) if code in g_codes]
    if smoothing:  # the controller's own smoothing (Fanuc, Haas): fircnc does it
        mode_word = {5.0: "P", 5.1: "Q", 8.0: "P"}.get(smoothing[0])  # G05 P10000, G05.1 Q1, G08 P1
        if block.gives(_POSE_LETTERS) or (mode_word is not None and mode_word not in values):
            raise fail(f"{groups['controller-smoothing']}: read as the controller's smoothing mode (Fanuc G05 "
                       f"P10000, G05.1 Q1, G08 P1), it needs its P or Q and takes no coordinates; LinuxCNC "
                       f"splines (G5, G5.1) and radius mode (G8) are not supported")
        for letter in ("P", "Q", "E", "R"):
            values.pop(letter, None)
        counts["controller smoothing modes (G5, G5.1, G8, G187) ignored"] += 1
    if "E" in values:
        raise fail(f"{values['E'][1]}: E belongs with G187")
    if 4.0 in g_codes:
        _dwell(values, out, counts, fail, block.spindle, state.spindle_speed)
    for letter in ("P", "Q"):
        if letter in values and state.motion not in CYCLES:
            raise fail(f"{values[letter][1]}: {letter} belongs with G4, G64 or a canned cycle")
    if "R" in values and state.motion not in (2.0, 3.0) + CYCLES:
        raise fail(f"{values['R'][1]}: R (arc radius) belongs with G2/G3")
    return False


def _dwell(values: dict[str, tuple[float, str]], out: _Builder, counts: Counter,
           fail: Callable[[str], FircncError], spindle: tuple[float, str] | None = None,
           spindle_speed: float | None = None) -> None:
    """G4 P (s; Fanuc/Haas X, Siemens F: see :func:`_apply_modal_codes`): a stop of that long
    where the motion has started. ``spindle``: the block's S word, for Siemens G4 S, a dwell of
    that many spindle revolutions at ``spindle_speed`` (rpm, the S programmed before; refused
    by name without one)."""
    if "P" not in values and "X" in values and len(values) == 1:  # (F is taken as the feed before)
        values["P"] = values.pop("X")  # Fanuc and Haas G04 X1.5: X is the dwell in s there
    if "P" not in values and spindle is not None:
        turns, text = spindle
        if not spindle_speed or spindle_speed <= 0:
            raise fail(f"{text}: G4 S (Siemens: a dwell in spindle revolutions) needs the spindle speed: program "
                       f"S (rpm) before it, or give the dwell in seconds (G4 F or G4 P)")
        values["P"] = (turns * 60.0 / spindle_speed, text)
        counts[SIEMENS_TURNS_COUNT] += 1
    if "P" not in values:
        raise fail("G4: a dwell needs P (seconds; Fanuc's X and Siemens' F seconds also read)")
    p_value, p_text = values.pop("P")
    if p_value < 0:
        raise fail(f"{p_text}: the dwell must not be negative")
    _count_millisecond_like(p_value, p_text, counts)
    if out.move["exact"]:
        out.stop_here(p_value)
        counts["dwells (G4)"] += 1
    else:  # the trajectory starts at rest where the motion does: time before it is not part of it
        counts["dwells before the first move ignored (the trajectory starts with the motion)"] += 1


def _block_tool_axis(block: _Block, state: _State, machine: Machine, rotary_names: dict[str, int],
                     fail: Callable[[str], FircncError]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The tool axis at the end of a line (I J K normalised, or the forward kinematics of the
    rotary angles, each checked against its range; else the last one), and the joints (rad, the
    rotary ones set) where the block gives rotary angles, else None. Updates the state's angles."""
    values = block.values
    has_vector, has_rotary = block.gives(_VECTOR_LETTERS), block.gives(_ROTARY_LETTERS)
    if has_vector and has_rotary:
        raise fail("a block must give the tool axis either as I J K or as rotary angles, not both")
    if has_vector and state.frame is not None:
        raise fail(f"{' '.join(values[k][1] for k in _VECTOR_LETTERS if k in values)}: tool vectors in a tilted "
                   f"working plane (G68.2) are not read: cancel it with G69, or give rotary angles")
    if has_vector:
        vec = np.array([values[k][0] if k in values else 0.0 for k in _VECTOR_LETTERS])
        norm = float(np.linalg.norm(vec))
        if norm < 1e-12:
            texts = " ".join(values[k][1] for k in _VECTOR_LETTERS if k in values)
            raise fail(f"{texts}: the tool vector is zero")
        state.rotary_known = False
        return vec / norm, None
    if not has_rotary:
        return state.axis, None
    q = np.zeros(len(machine.joints))
    low, high = machine.ranges()
    for name, col in rotary_names.items():
        if name in values:
            deg, text = values[name]
            new = deg + (state.rotary[name] if _word_incremental(values[name], state) else 0.0)
            rad = math.radians(new)
            if not low[col] - 1e-12 <= rad <= high[col] + 1e-12:
                raise fail(f"{text}: {name} is outside its range "
                           f"{math.degrees(low[col]):g}..{math.degrees(high[col]):g} deg")
            state.rotary[name] = new
        q[col] = math.radians(state.rotary[name])
    return forward_kinematics(machine, q[None, :])[1][0], q


def _programmed_time(state: _State, tip: np.ndarray, axis: np.ndarray, feed: float, duration: float,
                     tool_offset: float) -> float:
    """A feed move's programmed time (s) as the planner starts it (:func:`~fircnc.planner.programmed_pulses`):
    the tool tip's length at the feed (mm/s), or, where the tip stands, the Q path's (H =
    ``tool_offset`` mm times the tool axis's turn), G93's its own."""
    if math.isfinite(duration):
        return duration
    length = float(np.linalg.norm(tip - state.tip))
    if length <= 1e-9 and state.axis is not None:
        length = tool_offset * float(np.linalg.norm(axis - state.axis))
    return length / feed


def _apply_line(block: _Block, state: _State, out: _Builder, machine: Machine, rotary_names: dict[str, int],
                counts: Counter, fail: Callable[[str], FircncError], line: int) -> None:
    """A G0/G1 block: its end point and tool axis; held back while X Y Z are not all known
    before the motion starts; a move in rotary angles as chords along the joint path."""
    values, g_codes = block.values, block.g_codes
    moved = [k for k in values if k in _POSE_LETTERS]
    if not moved:
        return
    if state.motion is None:
        raise fail(f"{values[moved[0]][1]}: coordinates without a motion mode (G0/G1)")
    if 4.0 in g_codes:
        raise fail("G4: a dwell block must not also move")

    tip = _end_point(values, state)
    # the rotary joints of the last waypoint, where programmed (the start of a move in angles)
    before = np.array([math.radians(state.rotary[name]) for name in rotary_names]) \
        if block.gives(_ROTARY_LETTERS) and state.rotary_known else None
    axis, q = _block_tool_axis(block, state, machine, rotary_names, fail)
    has_rotary = q is not None

    rapid = state.motion == 0.0
    known = state.known_axes | {k for k in _AXIS_LETTERS if k in values}
    positioning = rapid or not block.gives(_AXIS_LETTERS)
    if not out.tip and positioning and (state.held_line is not None or known != set(_AXIS_LETTERS)):
        # a positioning block before the motion starts while X Y Z are not all known: held back,
        # and the motion starts where the one that makes them known leaves the tool
        state.known_axes, state.held_line = known, line
        if q is not None:
            state.held_joints = q
        if known != set(_AXIS_LETTERS):
            counts["positioning blocks before X Y Z were all known (the motion starts after them)"] += 1
        if has_rotary:
            state.rotary_known = True
        _end_move(state, tip, axis)
        if known == set(_AXIS_LETTERS):
            _start_held(state, out)
        return
    state.known_axes = known
    _start_held(state, out)
    feed, duration = (math.nan, math.nan) if rapid else _feed_of(state, values[moved[0]][1], fail)
    if before is not None and out.tip:  # (the first point has no move to it)
        rot = list(rotary_names.values())
        shares, joints = rotary_chords(machine, before, q[rot], rot,
                                       ROTARY_RAPID_CHORD_TOLERANCE if rapid else ROTARY_CHORD_TOLERANCE)
        if len(joints) > 1 and not rapid:  # a move at the pole whose free axis turns far slower than it
            move_time = _programmed_time(state, tip, axis, feed, duration, machine.controller.tool_offset)
            tolerance = state.ori_tol if math.isfinite(state.ori_tol) else machine.controller.orientation_tolerance
            if turned_on_pole(machine, before, q[rot], rot, move_time, tolerance):
                shares, joints = np.ones(1), joints[-1:]
                counts[POLE_FLIP_COUNT] += 1
        if len(joints) > 1:
            counts["moves in rotary angles as chords along the joint path"] += 1
        start = np.zeros(len(machine.joints))
        start[rot] = before
        if crosses_fold(machine, start, q):
            counts[FOLD_COUNT] += 1
    else:
        shares, joints = np.ones(1), [q]
    # the chords' axes from their joints; the block's own end point and axis, exactly, for the last;
    # each chord's tip and time its share of the move (the tip runs on its line as the joints turn)
    chord_axes = forward_kinematics(machine, np.array(joints[:-1]))[1] if len(joints) > 1 else []
    times = duration * np.diff(np.concatenate([[0.0], shares]))
    added = False
    for k, chord_joints in enumerate(joints, start=1):
        last = k == len(joints)
        chord_tip = tip if last else state.tip + shares[k - 1] * (tip - state.tip)
        chord_axis = axis if last else chord_axes[k - 1]
        added |= out.add(chord_tip, chord_axis, line, feed, float(times[k - 1]), rapid, state, chord_joints)
    if added:
        counts["blocks with motion"] += 1
        if 9.0 in g_codes:  # G9: this move ends in an exact stop
            out.stop_here()
    else:
        counts["zero-length moves dropped"] += 1
    if has_rotary:
        state.rotary_known = True
    _end_move(state, tip, axis)

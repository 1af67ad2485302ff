"""What a node accepts from the wire, in one place and without rclpy.

Every message the loop acts on (a measurement at the controller, a command and a disturbance
sample at the plant) goes through one check here before anything is computed from it:

1. **layout** — the joint names and array lengths of :mod:`rgpc_ros.interface`'s table;
2. **values** — finite and within the physical bounds (``limits.y_abs_max`` for outputs,
   disturbances and noise; ``limits.u_min``/``u_max`` and ``limits.u_abs_max`` for commands);
3. **stamp** — a sample index in ``[0, k_max(Te)]`` (the stamp's seconds fit builtin_interfaces'
   int32) that is the one expected: the node's rule (:class:`SampleGate`, or the plant's own
   window for disturbance samples) — lock-step: exactly the next sample; real time: after the
   last one answered and at most :data:`REAL_TIME_WINDOW` samples ahead — plus, after a
   silence, the samples the plant's clock has run through meanwhile; never a sample answered
   before (duplicates are not answered).

A check returns the decoded values or raises :class:`Refused` with a short ``reason`` (the
key it is counted under) and a ``detail`` saying what was wrong.  :class:`Refusals` counts
them by reason and tells the node when to log (throttled per reason).  The node goes on with
its last good value.
"""

import json
import math
import time
from collections import Counter

from .interface import ACTUATOR, D_NAME, ETA_NAME, Y_MEASURED, Y_TRUE, sample_of_ns

__all__ = ['Refused', 'Refusals', 'SampleGate', 'k_max', 'REAL_TIME_WINDOW',
           'DISTURBANCE_AHEAD_MAX', 'RESYNC_AFTER', 'LOG_THROTTLE', 'REASONS',
           'LAYOUT_REASONS', 'sample_index', 'measurement', 'measurement_values', 'command',
           'command_value',
           'disturbance', 'disturbance_window', 'accepted_measurement', 'accepted_command',
           'verdict', 'DESIGN_MAX_BYTES', 'DESIGN_MAX_DEPTH', 'DESIGN_ID_MAX', 'json_depth',
           'design_announcement']

#: largest sample index whose stamp k·Te still fits builtin_interfaces/Time (int32 seconds)
_INT32_MAX = 2 ** 31 - 1
#: real time: how many samples past the last answered one a measurement may be (a gap of
#: lost samples); further is not this loop's sample
REAL_TIME_WINDOW = 50
#: how many samples ahead of the plant a disturbance sample may be (the disturbance node's
#: ``window`` must stay below it): the plant's store of samples never holds more
DISTURBANCE_AHEAD_MAX = 10_000
#: wall seconds without an accepted measurement after which the controller follows the
#: stamps of a well-formed measurement again (the plant was restarted, or samples were lost)
RESYNC_AFTER = 1.0
#: wall seconds between two log lines of refusals with the same reason
LOG_THROTTLE = 2.0

#: reasons a message is refused, each counted under its own key
REASONS = ('names', 'lengths', 'non_finite', 'out_of_bounds', 'stamp_range', 'not_expected',
           'duplicate', 'stale', 'late', 'too_far_ahead', 'second_commander', 'malformed')

#: refusals that say the message is not one of this loop's (not answered even at its sample)
LAYOUT_REASONS = ('names', 'lengths')


class Refused(ValueError):
    """A message that is not acted on: ``reason`` (one of :data:`REASONS`) and ``detail``."""

    def __init__(self, reason, detail):
        super().__init__(f'{reason}: {detail}')
        self.reason, self.detail = reason, detail


def k_max(te):
    """Largest sample index whose stamp k·Te [s] has int32 seconds (stamps beyond wrap)."""
    return int(_INT32_MAX / te) - 1


def sample_index(sec, nanosec, te):
    """Sample index of a stamp, refused when it is negative or beyond :func:`k_max`."""
    k = sample_of_ns(int(sec) * 1_000_000_000 + int(nanosec), te)
    if k < 0 or k > k_max(te):
        raise Refused('stamp_range', f'stamp {sec}.{int(nanosec):09d} s is sample {k}, '
                      f'outside 0 … {k_max(te)}')
    return k


def _layout(what, names, arrays, expected_names, lengths):
    if list(names) != list(expected_names):
        raise Refused('names', f'{what} names {list(names)!r}, expected {list(expected_names)!r}')
    for field, n in lengths.items():
        if len(arrays[field]) != n:
            raise Refused('lengths', f'{what} {field} has {len(arrays[field])} entries, '
                          f'expected {n}')


def _bounded(what, values, bound):
    for name, v in values.items():
        v = float(v)
        if not math.isfinite(v):
            raise Refused('non_finite', f'{what} {name} = {v}')
        if abs(v) > bound:
            raise Refused('out_of_bounds', f'{what} {name} = {v:.6g}, |{name}| > {bound:g}')


def measurement(names, position, effort):
    """Layout of a /rgpc/measurement (names [Y_MEASURED, Y_TRUE], position [y_m, y],
    effort [u(k−1), u(k−1)]) → ``(y_measured, u_prev)``; raises :class:`Refused` for a wrong
    layout.  The values are checked apart (:func:`measurement_values`): at the expected
    sample a bad value is a sensor fault the controller answers by holding its command."""
    _layout('measurement', names, {'position': position, 'effort': effort},
            (Y_MEASURED, Y_TRUE), {'position': 2, 'effort': 2})
    return float(position[0]), float(effort[0])


def measurement_values(y_measured, u_prev, y_abs_max):
    """Raise :class:`Refused` when the measured y or the held u is not finite and bounded."""
    _bounded('measurement', {'y': y_measured}, y_abs_max)
    if not math.isfinite(u_prev):
        raise Refused('non_finite', f'measurement u(k−1) = {u_prev}')


def command(names, position, effort, u_min, u_max, u_abs_max):
    """Layout of a /rgpc/command (names [ACTUATOR], position [w], effort [u]) → ``u``;
    raises :class:`Refused` for a wrong layout, a non-finite u or one beyond the actuator's
    limits (``u_min`` ≤ u ≤ ``u_max``, |u| ≤ ``u_abs_max``)."""
    _layout('command', names, {'position': position, 'effort': effort}, (ACTUATOR,),
            {'position': 1, 'effort': 1})
    return command_value(effort[0], u_min, u_max, u_abs_max)


def command_value(u, u_min, u_max, u_abs_max):
    """A command's u, finite and within the actuator's limits (``u_min`` ≤ u ≤ ``u_max``,
    |u| ≤ ``u_abs_max``), or :class:`Refused` — whatever message carried it."""
    u = float(u)
    _bounded('command', {'u': u}, u_abs_max)
    if not u_min <= u <= u_max:
        raise Refused('out_of_bounds', f'command u = {u:.6g} outside the actuator limits '
                      f'[{u_min:g}, {u_max:g}]')
    return u


def disturbance(names, position, y_abs_max):
    """Layout of a /rgpc/disturbance (names [D_NAME, ETA_NAME], position [d, η]) →
    ``(d, η)``, each finite and within ``y_abs_max``."""
    _layout('disturbance', names, {'position': position}, (D_NAME, ETA_NAME), {'position': 2})
    d, eta = float(position[0]), float(position[1])
    _bounded('disturbance', {'d': d, 'η': eta}, y_abs_max)
    return d, eta


def disturbance_window(names, position, y_abs_max):
    """Layout of a /rgpc/disturbance window of n ≥ 1 samples (names [D_NAME, ETA_NAME] × n,
    position [d(k), η(k), d(k+1), η(k+1), …]) → list of ``(d, η)``, every value finite and
    within ``y_abs_max``; n = 1 is :func:`disturbance`'s message."""
    n = len(names) // 2
    if n < 1 or n > DISTURBANCE_AHEAD_MAX or list(names) != _DIST_PAIR * n:
        head = list(names)[:4]
        raise Refused('names', f'disturbance names {head!r}{" …" if len(names) > 4 else ""}, '
                      f'expected {list(_DIST_PAIR)!r} repeated once per sample')
    if len(position) != 2 * n:
        raise Refused('lengths', f'disturbance position has {len(position)} entries, '
                      f'expected {2 * n}')
    if n == 1:
        return [disturbance(names, position, y_abs_max)]
    v = position if isinstance(position, (list, tuple)) else list(position)
    if not all(math.isfinite(x) and -y_abs_max <= x <= y_abs_max for x in v):
        for i in range(n):
            disturbance(_DIST_PAIR, v[2 * i:2 * i + 2], y_abs_max)      # raises the reason
    return [(float(v[i]), float(v[i + 1])) for i in range(0, 2 * n, 2)]


#: largest /rgpc/design announcement read [bytes] (the design server's summary is < 2 KB)
DESIGN_MAX_BYTES = 65_536
#: deepest nesting of JSON arrays and objects read in an announcement (the summary has 3)
DESIGN_MAX_DEPTH = 16
#: longest design_id read [characters] (``<64 hex>@<ns>`` has 84)
DESIGN_ID_MAX = 256
#: announcement refusals, each counted under ``refused.design.<reason>``
DESIGN_REASONS = ('too_large', 'too_deep', 'not_json', 'schema', 'not_served')


def json_depth(text):
    """Deepest nesting of arrays and objects in JSON ``text``, by one scan without recursion
    (brackets inside strings do not count); for text that is not JSON the count is still
    finite.  Checked before ``json.loads``, whose recursion a deep text exhausts."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == '\\':
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in '[{':
            depth += 1
            if depth > deepest:
                deepest = depth
        elif ch in ']}':
            depth -= 1
    return deepest


def design_announcement(text):
    """The design_id of a /rgpc/design announcement (the design server's JSON summary);
    raises :class:`Refused` for one too large (:data:`DESIGN_MAX_BYTES`), too deep
    (:data:`DESIGN_MAX_DEPTH`), not JSON, or not an object with a non-empty string
    ``design_id`` of at most :data:`DESIGN_ID_MAX` characters."""
    if len(text) > DESIGN_MAX_BYTES:
        raise Refused('too_large', f'announcement of {len(text)} bytes, more than '
                      f'{DESIGN_MAX_BYTES}')
    depth = json_depth(text)
    if depth > DESIGN_MAX_DEPTH:
        raise Refused('too_deep', f'announcement nested {depth} deep, more than '
                      f'{DESIGN_MAX_DEPTH}')
    try:
        summary = json.loads(text)
    except ValueError as exc:
        raise Refused('not_json', f'announcement is not JSON ({exc})') from None
    design_id = summary.get('design_id') if isinstance(summary, dict) else None
    if not isinstance(design_id, str) or not 0 < len(design_id) <= DESIGN_ID_MAX:
        raise Refused('schema', 'announcement without a design_id string of 1 … '
                      f'{DESIGN_ID_MAX} characters')
    return design_id


_DIST_PAIR = [D_NAME, ETA_NAME]
_MEAS_NAMES = [Y_MEASURED, Y_TRUE]
_CMD_NAMES = [ACTUATOR]


# -- the hot path: a message that passes every check, without building a refusal ------------
# Each returns what the full check returns for a message it accepts, and None for any other
# message (the caller then runs the full check, which says why).

def accepted_measurement(names, position, effort, y_abs_max):
    """y_measured of a well-formed, finite, bounded /rgpc/measurement, else None."""
    if names != _MEAS_NAMES or len(position) != 2 or len(effort) != 2:
        return None
    y, u = position[0], effort[0]
    if math.isfinite(y) and -y_abs_max <= y <= y_abs_max and math.isfinite(u):
        return float(y)
    return None


def accepted_command(names, position, effort, u_min, u_max, u_abs_max):
    """u of a well-formed /rgpc/command within the actuator limits, else None."""
    if names != _CMD_NAMES or len(position) != 1 or len(effort) != 1:
        return None
    u = effort[0]
    if math.isfinite(u) and u_min <= u <= u_max and -u_abs_max <= u <= u_abs_max:
        return float(u)
    return None


def verdict(decode, sample):
    """Judge one message: ``decode()`` checks layout and values and returns the values,
    ``sample()`` checks the stamp and returns the sample index.  Returns ``(values, k,
    refusal, expected)``: ``refusal`` is the first :class:`Refused` (layout, then values,
    then stamp) or None; ``expected`` says whether the stamp is the sample to answer now
    with the layout right (a bad value there is answered with the last good one)."""
    values = refusal = k = None
    try:
        values = decode()
    except Refused as exc:
        if exc.reason in LAYOUT_REASONS:
            return None, None, exc, False
        refusal = exc
    try:
        k = sample()
        expected = True
    except Refused as exc:
        refusal, expected = refusal or exc, False
    return values, k, refusal, expected


class SampleGate:
    """Which sample index a node answers next: each once, in order.

    ``window`` = 1: exactly the next sample (lock-step); > 1: any sample after the last one
    answered and at most ``window`` ahead (real time, where samples may be lost).  The first
    sample (and, after :meth:`resync`, the next one) is taken whatever its index.
    """

    def __init__(self, window=1):
        self.window = int(window)
        self.last = None          #: last sample index answered

    def check(self, k, window=None):
        """Raise :class:`Refused` unless ``k`` is the sample to answer now (``window``: how
        far ahead this time; default :attr:`window`)."""
        last = self.last
        if last is None:
            return
        if k == last:
            raise Refused('duplicate', f'sample {k} was answered already')
        if k < last:
            raise Refused('stale', f'sample {k} is before the last answered, {last}')
        window = self.window if window is None else int(window)
        if k > last + window:
            want = f'{last + 1}' if window == 1 else f'{last + 1} … {last + window}'
            raise Refused('not_expected', f'sample {k}, expected {want}')

    def answered(self, k):
        self.last = k

    def resync(self):
        self.last = None


class Refusals:
    """Counts refused messages by reason and throttles their log lines per reason."""

    def __init__(self, period=LOG_THROTTLE, clock=time.monotonic):
        self.counts = Counter()
        self._period, self._clock = period, clock
        self._logged = {}           # reason → wall time of its last log line
        self._unlogged = Counter()  # refusals since that line

    def refuse(self, what, exc):
        """Count ``exc`` (a :class:`Refused`) for ``what`` (e.g. 'measurement'); return the
        line to log now, or None while the reason's log is throttled."""
        key = f'{what}.{exc.reason}'
        self.counts[key] += 1
        now = self._clock()
        if now - self._logged.get(key, -math.inf) < self._period:
            self._unlogged[key] += 1
            return None
        more = self._unlogged.pop(key, 0)
        self._logged[key] = now
        tail = f' (and {more} more since the last report)' if more else ''
        return f'refused {what}: {exc.detail}{tail}; total {self.counts[key]}'

    @property
    def total(self):
        return sum(self.counts.values())

    def as_dict(self):
        """Counts as diagnostics key → value: ``refused.<what>.<reason>``."""
        return {f'refused.{k}': v for k, v in sorted(self.counts.items())}

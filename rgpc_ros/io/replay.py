"""The one reader of loop signals: any recording (this package's, a rig's) → a run's samples.

Used by ``rgpc replay``, ``rgpc identify`` and the demo's report. It reads an MCAP file or a
rosbag2 directory (:class:`~rgpc_ros.io.recording.RecordingReader`, streaming), takes the
loop's signals from the topics a :class:`~rgpc_ros.io.mapping.LoopMapping` names
(:mod:`.mapping`) — by default this package's layout (doc/ros-interface.md):
``/rgpc/measurement`` JointState (``actuator_measured`` y + η, ``actuator_true`` y, effort =
the command the plant held, u(k − 1)), ``/rgpc/command`` JointState (``actuator``: position
w(k), effort u(k)) — or a rig's: ``/joint_states`` (one joint of several, any state interface),
a controller's ``~/commands`` (std_msgs/Float64MultiArray ``data[i]``, no stamp).

Samples (memory and time O(messages), never O(stamp value)):

* **Te**: the recording's ``rgpc`` record when present, else ``te`` when given, else inferred
  from the measurement's stamp spacing (median step, refined by least squares); a record or
  ``te`` that the stamps contradict by more than :data:`TE_TOLERANCE` is refused with both
  figures.
* **Index**: sample k = the nearest point of the grid ``origin + k·Te`` fitted to the
  measurement's stamps (origin: the first stamp, or 0 when the ``rgpc`` record says the
  stamps are the loop's own time k·Te).  Each stamp's distance from its grid point is the
  jitter, reported (max, p99, in units of Te); beyond :data:`JITTER_LIMIT`·Te the recording
  is refused with the figures (a sample cannot be told from its neighbour).
* **Messages without a stamp** (Float64MultiArray, a JointState stamped 0) are placed by
  receive (log) time: interpolated between the measurements' receive times, and given to the
  measurement they follow — the sample whose window, from ¼ of a period before the topic's
  typical lag (its circular mean over the run, taken in [−¼, ¾) of a period) to ¾ after it,
  holds them: a command answers the measurement it follows, and a busy recorder or answering
  node makes it later, seldom earlier.  Their lateness is reported as their jitter, never
  refused: one too late to tell shows as two commands for one sample and none for the one
  before (a gap).
* **Runs**: a measurement stamp (or ``/clock``) going back — a restarted plant — starts a
  new run; each is a :class:`Segment`, and one (the last by default) is analysed.
* **Two commands for one sample** (two controllers publishing) are reported; where the
  measurement carries the applied command (this package's layout: measurement k + 1's effort
  is u(k) as the plant held it), u is the applied one wherever they disagree, said in one
  line.
* **Gaps**: every sample of the run's span (or of the planned run, from the record) without
  a measurement or a command is listed per topic (as ranges, O(messages)); a recording that
  starts late (a stamp offset) is not a loss.
"""

import json
import math
from dataclasses import dataclass

import numpy as np

from ..core.config import validate
from ..core.design import scenario_from
from ..core.errors import RgpcError
from ..core.simulate import Signals, table1_metrics
from .mapping import LoopMapping, read_series
from .recording import RecordingReader

__all__ = ['Run', 'Segment', 'load_run', 'compare_runs', 'JITTER_LIMIT', 'TE_TOLERANCE']

#: a stamp (or receive time) farther than this fraction of Te from its sample's grid point
#: is refused: up to it a sample is told from its neighbours without doubt
JITTER_LIMIT = 0.3
#: a message without a stamp is given to the measurement it follows: from this fraction of
#: Te before its topic's typical lag to 1 − EARLY after it
EARLY = 0.25
#: Te given (record, ``te``) and Te of the stamps may differ by this much (relative)
TE_TOLERANCE = 0.02
#: at most this many missing k are listed one by one (:attr:`Run.missing`)
MISSING_LIST_MAX = 1_000_000
_NS = 1_000_000_000


# -- runs, Te and the sample grid -----------------------------------------------------------------
@dataclass
class Segment:
    """One run inside a recording (a plant that restarted starts a new one)."""

    index: int              #: 1-based
    log_start: int          #: receive time of its first message (ns)
    log_end: int
    measurements: int
    first_stamp: int        #: ns
    last_stamp: int
    window: tuple = (0, 0)  #: [from, to) receive times (ns) of the messages it takes

    def text(self):
        return (f'run {self.index}: {self.measurements} measurements, stamps '
                f'{self.first_stamp / _NS:.6g}–{self.last_stamp / _NS:.6g} s')


def _backward(values, log):
    """Log times at which ``values`` (ns, log-time order) go back by more than half a step."""
    if len(values) < 3:
        return []
    d = np.diff(values)
    pos = d[d > 0]
    if not pos.size:
        return []
    step = float(np.median(pos))
    return [int(log[i + 1]) for i in np.flatnonzero(d < -0.5 * step)]


def _segments(series):
    """Run boundaries (log times) from the measurement's stamps and /clock going back."""
    m = series['measurement']
    s, lg = m.arrays()
    key = np.where(s >= 0, s, lg)
    cuts = _backward(key, lg)
    c = series['clock']
    if c.stamp:
        cs, cl = c.arrays()
        for t in _backward(cs, cl):
            if not any(abs(t - x) < _NS for x in cuts):
                cuts.append(t)
    cuts = sorted(cuts)
    edges = [-2 ** 62] + cuts + [2 ** 62]
    segs = []
    for i in range(len(edges) - 1):
        sel = (lg >= edges[i]) & (lg < edges[i + 1])
        if not sel.any():
            continue
        ks = key[sel]
        segs.append(Segment(len(segs) + 1, int(lg[sel][0]), int(lg[sel][-1]),
                            int(sel.sum()), int(ks.min()), int(ks.max()),
                            (edges[i], edges[i + 1])))
    return segs


def _te_from_stamps(stamps):
    """(Te, steps used) inferred from sorted distinct stamps (ns): median step, refined by a
    least-squares line through the stamps on their nearest sample indices."""
    u = np.unique(stamps)
    if len(u) < 3:
        return None, len(u)
    d = np.diff(u).astype(float)
    step = float(np.median(d))
    if step <= 0:
        return None, len(u)
    # sample indices step by step (each step a whole number of periods, ± the jitter), so an
    # error of the median does not accumulate over the run
    k = np.concatenate([[0.0], np.cumsum(np.maximum(np.rint(d / step), 1.0))])
    kk = k - k.mean()
    te = float(kk @ (u - u[0] - (u - u[0]).mean()) / (kk @ kk)) / _NS
    return float(f'{te:.6g}'), len(u) - 1


def _phase(x, low=-0.5):
    """Circular mean of the fractional parts of ``x`` (in sample units), in [low, low + 1)."""
    if not len(x):
        return 0.0
    ang = np.angle(np.mean(np.exp(2j * np.pi * x))) / (2 * np.pi)
    return float((ang - low) % 1.0 + low)


@dataclass
class _Placed:
    """One role's samples: k (int64), the index into the series, jitter (|dev| in Te)."""

    k: np.ndarray
    idx: np.ndarray
    dev: np.ndarray


def _place_stamped(stamps, origin_ns, te):
    x = (stamps - origin_ns).astype(float) / (te * _NS)
    k = np.rint(x)
    return k.astype(np.int64), np.abs(x - k)


def _place_by_log(log, meas_log, meas_k, te):
    """k of messages without a stamp from their receive times (see the module docstring)."""
    order = np.argsort(meas_log, kind='stable')
    ml, mk = meas_log[order].astype(float), meas_k[order].astype(float)
    x = np.interp(log.astype(float), ml, mk)
    step = te * _NS
    x = np.where(log < ml[0], mk[0] + (log - ml[0]) / step, x)
    x = np.where(log > ml[-1], mk[-1] + (log - ml[-1]) / step, x)
    phi = _phase(x, low=-EARLY)
    k = np.floor(x - phi + EARLY)
    return k.astype(np.int64), np.abs(x - phi - k), phi


def _jitter_stats(dev):
    if not len(dev):
        return {'max': 0.0, 'p99': 0.0}
    return {'max': float(np.max(dev)), 'p99': float(np.percentile(dev, 99))}


def _jitter_check(path, what, dev, te, source):
    out = _jitter_stats(dev)
    bad = int(np.sum(dev > JITTER_LIMIT))
    if bad:
        raise RgpcError(
            f'{path}: jitter beyond the limit: {bad} of {len(dev)} {what} {source} are more '
            f'than {JITTER_LIMIT}·Te from their sample (max {out["max"]:.2f}·Te, p99 '
            f'{out["p99"]:.2f}·Te, Te = {te:g} s): the samples cannot be told apart')
    return out


def _ranges_of(present, lo, hi):
    """Missing [a, b] ranges of [lo, hi) given the sorted distinct present k."""
    out = []
    p = present[(present >= lo) & (present < hi)]
    if not p.size:
        return [(lo, hi - 1)] if hi > lo else []
    if p[0] > lo:
        out.append((lo, int(p[0]) - 1))
    d = np.diff(p)
    for i in np.flatnonzero(d > 1):
        out.append((int(p[i]) + 1, int(p[i + 1]) - 1))
    if p[-1] < hi - 1:
        out.append((int(p[-1]) + 1, hi - 1))
    return out


# -- the run ---------------------------------------------------------------------------------------
class Run:
    """A recording read back: ``signals``, ``scenario``, ``params``, ``law``, ``note``; how it
    was read (``te``, ``te_source``, ``jitter``, ``segments``, ``notes``)."""

    def __init__(self, path, signals, scenario, params, law, note, counts, switches,
                 missing=None, expected=None, lost=None, **info):
        self.path, self.signals, self.scenario = path, signals, scenario
        self.params, self.law, self.note, self.counts = params, law, note, counts
        self.switches = switches
        #: topic ('measurement', 'command') → missing [first, last] ranges of k
        self.missing_ranges = missing or {}
        #: samples the run should have
        self.expected = expected if expected is not None else len(signals.t)
        #: messages the recorder's middleware reported lost (None: not recorded)
        self.lost = lost
        self.te = info.get('te', params.get('plant.te') if params else None)
        self.te_source = info.get('te_source', 'rgpc record')
        self.jitter = info.get('jitter', {})
        self.segments = info.get('segments', [])
        self.segment = info.get('segment', 1)
        self.notes = info.get('notes', [])           #: one line each, said by replay/identify
        self.has_record = info.get('has_record', True)
        self.first_k = info.get('first_k', 0)
        self.double_commands = info.get('double_commands', 0)
        self.applied_replaced = info.get('applied_replaced', 0)
        self.reference = info.get('reference', 'command position')
        self.mapping = info.get('mapping', LoopMapping())

    @property
    def missing(self):
        """topic → the missing k, listed (up to :data:`MISSING_LIST_MAX` per topic)."""
        out = {}
        for topic, rs in self.missing_ranges.items():
            ks = []
            for a, b in rs:
                ks.extend(range(a, min(b + 1, a + MISSING_LIST_MAX - len(ks))))
                if len(ks) >= MISSING_LIST_MAX:
                    break
            out[topic] = ks
        return out

    def missing_count(self, topic):
        return sum(b - a + 1 for a, b in self.missing_ranges.get(topic, []))

    @property
    def samples(self):
        """Samples with both measurement and command (what the signals hold)."""
        return int(len(self.signals.t))

    @property
    def complete(self):
        return (self.samples == self.expected and not self.note and len(self.segments) <= 1
                and not self.double_commands)

    def gap_text(self):
        """The gaps in words: 'none', or per topic how many samples and which k."""
        parts = []
        for topic, rs in self.missing_ranges.items():
            if rs:
                parts.append(f'{topic}: {self.missing_count(topic)} missing (k '
                             f'{_ranges_text(rs)})')
        if self.lost:
            parts.append(f'{self.lost} messages reported lost by the recorder')
        return '; '.join(parts) if parts else 'none'

    def metrics(self):
        m = table1_metrics(self.signals, self.scenario)
        return {k: (v if v is None or np.isfinite(v) else None) for k, v in m.items()}


def _ranges_text(rs, limit=8):
    """[(3, 5), (9, 9)] → '3–5, 9' (at most ``limit`` ranges, then '…')."""
    out = [f'{a}' if a == b else f'{a}–{b}' for a, b in rs[:limit]]
    return ', '.join(out) + (', …' if len(rs) > limit else '')


def _record(reader, path):
    meta = reader.metadata.get('rgpc')
    if meta is None:
        return None, {}
    try:
        return validate(json.loads(meta.get('params', '{}')), strict=False), meta
    except (ValueError, RgpcError) as exc:
        raise RgpcError(f'{path}: the run parameters in the recording are unreadable '
                        f'({exc})') from exc


def _inventory(reader):
    return ', '.join(f'{t} ({s})' for t, (s, _m) in sorted(reader.channels.items())) or 'none'


def load_run(path, mapping=None, te=None, segment=None):
    """Read a recording (MCAP file or rosbag2 directory) into a :class:`Run`.

    ``mapping`` (:class:`LoopMapping`) says where the signals are, ``te`` [s] gives the
    sampling period when the recording has no ``rgpc`` record, ``segment`` picks a run
    (1-based; default the last).  RgpcError, one line, when the recording cannot give the
    loop's samples: no loop topics, a mapping that matches nothing, Te not determinable or
    contradicted by the stamps, jitter beyond :data:`JITTER_LIMIT`.

    The stages: the messages of the mapping's topics
    (:func:`~rgpc_ros.io.mapping.read_series`), the run picked (:func:`_segments`), Te
    (:func:`_sample_period`), the measurement's sample grid (:func:`_measurement_grid`), the
    other roles placed on it (:func:`_place_roles`), one value per sample (:func:`_by_sample`,
    :func:`_commands_by_sample`), the signals."""
    mp = mapping or LoopMapping()
    if te is not None and not (np.isfinite(te) and te > 0):
        raise RgpcError(f'--te {te}: expected a positive number of seconds')
    reader = RecordingReader(path)
    series, laws = read_series(reader, mp)
    params, meta = _record(reader, path)
    has_record = params is not None
    _require_samples(path, reader, mp, series)
    segs = _segments(series)
    pick = len(segs) if segment is None else int(segment)
    if not 1 <= pick <= len(segs):
        raise RgpcError(f'--run {segment}: the recording holds {len(segs)} run(s)')
    lo, hi = segs[pick - 1].window
    notes = []
    if len(segs) > 1:
        notes.append(f'the recording holds {len(segs)} runs (a plant restarted: stamps went '
                     f'back): {"; ".join(s.text() for s in segs)}; analysing run {pick} '
                     '(--run N to choose)')
    sel = {r: (np.array(s.log, np.int64) >= lo) & (np.array(s.log, np.int64) < hi)
           if s.log else np.zeros(0, bool) for r, s in series.items()}
    ms, ml = series['measurement'].arrays(sel['measurement'])
    te_used, te_source = _sample_period(path, mp, ms, ml,
                                        params['plant.te'] if has_record else None, te)
    grid = _measurement_grid(path, ms, ml, te_used,
                             params['scenario.duration'] if has_record else None)
    placed, phases, jitter = _place_roles(path, series, sel, grid, ml, te_used)
    jitter = {'measurement': grid.jitter, **jitter}
    if 'command' not in placed:
        raise RgpcError(f'{path}: no command samples in run {pick}')
    mk, ck, loop_time = grid.k, placed['command'].k, grid.loop_time
    k_first = _first_sample(grid, ck, notes)
    meas, dup_meas = _by_sample(mk, np.flatnonzero(sel['measurement']),
                                series['measurement'].values)
    if dup_meas:
        notes.append(f'{dup_meas} measurement(s) for a sample already measured (kept the '
                     'first)')
    chosen, double, replaced = _commands_by_sample(placed['command'], series['command'].values,
                                                   meas, mp.rgpc_measurement)
    if double:
        notes.append(f'two commands for {double} sample(s): two controllers publishing?'
                     + ('' if mp.rgpc_measurement else ' (kept the first received)'))
    if replaced:
        notes.append(f'the recorded command disagrees with the applied one (measurement '
                     f'effort, u(k) held at k + 1) at {replaced} sample(s): using the applied')
    ref = None
    if 'reference' in placed:
        ref, _ = _by_sample(placed['reference'].k, placed['reference'].idx,
                            series['reference'].values)
    dist = _disturbance_by_sample(series['disturbance'], sel['disturbance'], grid.origin,
                                  te_used)
    ks = np.array(sorted(k for k in meas if k in chosen), np.int64)
    planned = (int(round(params['scenario.duration'] / te_used)) + 1) if has_record else 0
    k_first, end = _span(mk, ck, k_first, planned if loop_time else 0, loop_time, notes)
    expected, missing = end - k_first, _missing(placed, mk, k_first, end)
    if not len(ks):
        raise RgpcError(f'{path}: no matching measurement/command samples in the recording '
                        f'({reader.note or "topics: " + _inventory(reader)})')
    sig, ref_src = _signals(ks, meas, chosen, ref, dist, mp,
                            ks if loop_time else ks - k_first, te_used)
    for role in ('measurement', 'command', 'reference'):
        if series[role].unmatched:
            notes.append(f'{series[role].unmatched} {role} message(s) did not match '
                         f'({series[role].reason})')
    base = params if has_record else validate({'plant.te': te_used}, strict=False)
    law = meta.get('law') or (laws[0] if laws else '')
    shift = 0 if loop_time else k_first
    missing = {t: [(a - shift, b - shift) for a, b in rs] for t, rs in missing.items()}
    return Run(path, sig, scenario_from(base), base, law, reader.note,
               _counts(mp, series), laws[1:],
               missing=missing, expected=expected, lost=_lost_in(reader.metadata),
               te=te_used, te_source=te_source, jitter=jitter, segments=segs, segment=pick,
               notes=notes, has_record=has_record, first_k=k_first - shift,
               double_commands=double, applied_replaced=replaced, reference=ref_src,
               mapping=mp, phases=phases)


def _first_sample(grid, ck, notes):
    """The file's first sample index: 0 when the stamps are the loop's time (its first
    sample, with a note, when the recording starts later), else the first sample in it (the
    run's k counted from there, with a note); ``ck``: the commands' samples."""
    first_k = int(min(grid.k.min(), ck.min()))
    if grid.loop_time and first_k > 0:
        notes.append(f'the recording starts at sample {first_k} (stamp {grid.first / _NS:g} '
                     's of the loop): the samples before it are not in the file (not counted '
                     'as missing)')
        return first_k
    if not grid.loop_time and grid.first > 0:
        notes.append(f'samples indexed from the first stamp ({grid.first / _NS:.9g} s)')
    return first_k if not grid.loop_time else 0


def _span(mk, ck, k_first, planned, loop_time, notes):
    """(first, end) of the samples the run is judged on: from ``k_first`` to the later of the
    last sample recorded and the ``planned`` end of the run (0: none planned).  A rig's
    recording (stamps not the loop's time): the rig's state runs before the first command and
    after the last (an experiment started and stopped while the rig runs), so the run is the
    span both cover; the edges outside it are said in ``notes``, not counted as lost."""
    end = max(planned, int(max(mk.max(), ck.max())) + 1)
    if not loop_time:
        lo, hi = int(max(mk.min(), ck.min())), int(min(mk.max(), ck.max())) + 1
        edges = [f'{n} at the {where}' for n, where in ((lo - k_first, 'start'),
                                                         (end - hi, 'end')) if n > 0]
        if edges and hi > lo:
            notes.append('samples with only a measurement or only a command outside the span '
                         f'both cover (not counted as missing): {", ".join(edges)}')
            return lo, hi
    return k_first, end


def _missing(placed, mk, k_first, end):
    """{role: [(first, end), …] missing} over samples ``k_first`` … ``end`` − 1."""
    missing = {'measurement': _ranges_of(np.unique(mk), k_first, end),
               'command': _ranges_of(np.unique(placed['command'].k), k_first, end)}
    if 'reference' in placed:
        missing['reference'] = _ranges_of(np.unique(placed['reference'].k), k_first, end)
    return missing


def _require_samples(path, reader, mp, series):
    """RgpcError unless every role the mapping names has stamped messages: the topic is
    not in the recording, or none of its messages matched."""
    for role, src in (('measurement', mp.measurement), ('command', mp.command),
                      ('reference', mp.reference)):
        if src is None or series[role].stamp:
            continue
        if src.topic not in reader.channels:
            raise RgpcError(f'{path}: no loop topics: {src.topic} is not in the recording '
                            f'(topics: {_inventory(reader)}); map yours with --measurement '
                            'TOPIC[:JOINT] --command TOPIC[:JOINT|INDEX]'
                            + (f' ({reader.note})' if reader.note else ''))
        raise RgpcError(f'{path}: no matching {role} samples: ' +
                        (series[role].reason or f'{src.topic} holds no messages'))


def _sample_period(path, mp, ms, ml, te_record, te_given):
    """(Te [s], where it came from): ``te_given`` (--te) or the recording's record
    ``te_record``, each checked against the measurement's stamps (or, with fewer than three
    stamped, its receive times ``ml``), else inferred from them."""
    stamped = ms >= 0
    te_inf, steps = _te_from_stamps(ms[stamped] if stamped.sum() >= 3 else ml)
    src_name = f'{mp.measurement.topic} ' + ('stamps' if stamped.sum() >= 3 else
                                             'receive times')
    given = [(v, n) for v, n in ((te_record, "the recording's rgpc record"),
                                 (te_given, '--te')) if v is not None]
    for v, n in given:
        if te_inf is not None and abs(te_inf - v) > TE_TOLERANCE * v:
            raise RgpcError(f'{path}: Te: {n} says {v:g} s but the {src_name} are '
                            f'{te_inf:g} s apart (median of {steps} steps); give the right '
                            '--te or check the recording')
    if te_given is not None:
        return te_given, '--te'
    if te_record is not None:
        return te_record, 'rgpc record'
    if te_inf is not None:
        return te_inf, f'inferred from the {src_name}'
    raise RgpcError(f'{path}: Te not determinable: {mp.measurement.topic} has {steps + 1} '
                    'distinct stamp(s) in this run; give --te SECONDS')


@dataclass
class _Grid:
    """The measurement's samples: ``k`` per message, ``first`` stamp [ns], ``origin`` [ns] of
    sample 0, ``loop_time`` (the stamps are the loop's k·Te), ``jitter`` (its check)."""

    k: np.ndarray
    first: int
    origin: int
    loop_time: bool
    jitter: dict


def _measurement_grid(path, ms, ml, te, duration):
    """The sample grid the measurement's stamps (receive times where unstamped) lie on: its
    phase fitted, or sample 0 at time 0 when the stamps are the loop's time (the recording
    has a record, ``duration`` [s], and the stamps lie within the run)."""
    stamped = ms >= 0
    key = np.where(stamped, ms, ml)
    first = int(key.min())
    x = (key - first).astype(float) / (te * _NS)
    origin = first + int(round(_phase(x) * te * _NS))
    loop_time = duration is not None and first / (te * _NS) <= duration / te + 1
    if loop_time:
        origin = 0
    k, dev = _place_stamped(key, origin, te)
    jitter = _jitter_check(path, 'measurement', dev, te,
                           'stamps' if stamped.all() else 'receive times')
    return _Grid(k, first, origin, bool(loop_time), jitter)


def _place_roles(path, series, sel, grid, ml, te):
    """The command and reference messages on the measurement's grid: by stamp, or, with no
    stamp (a Float64MultiArray), by receive time against the measurement's.  Returns
    ({role: _Placed}, {role: phase of the receive-time placement}, {role: jitter check})."""
    placed, phases, jitter = {}, {}, {}
    for role in ('command', 'reference'):
        ser = series[role]
        if not ser.stamp:
            continue
        s, lg = ser.arrays(sel[role])
        if not len(s):
            continue
        k = np.zeros(len(s), np.int64)
        dev = np.zeros(len(s))
        st = s >= 0
        if st.any():
            k[st], dev[st] = _place_stamped(s[st], grid.origin, te)
        if (~st).any():
            k[~st], dev[~st], phases[role] = _place_by_log(lg[~st], ml, grid.k, te)
        if st.any():
            _jitter_check(path, role, dev[st], te, 'stamps')
        jitter[role] = _jitter_stats(dev)
        placed[role] = _Placed(k, np.flatnonzero(sel[role]), dev)
    return placed, phases, jitter


def _by_sample(ks, idx, values):
    """{k: value} of the messages ``idx`` placed at samples ``ks``, the first one kept per
    sample, and how many were not (a second message for a sample)."""
    out, dup = {}, 0
    for k, i in zip(ks.tolist(), idx.tolist()):
        if k in out:
            dup += 1
            continue
        out[k] = values[i]
    return out, dup


def _commands_by_sample(placed, values, meas, applied_known):
    """{k: (u, w)} of the commands: where the measurement reports the command the plant held
    (``applied_known``: the rgpc layout, u(k) in the effort of measurement k + 1) that one,
    and the recorded command nearest to it; else the first received.  Returns (that, how
    many samples had two or more commands, at how many the recorded one was replaced)."""
    cmds = {}
    for k, i in zip(placed.k.tolist(), placed.idx.tolist()):
        cmds.setdefault(k, []).append(values[i])
    double = sum(1 for v in cmds.values() if len(v) > 1)
    replaced = 0
    chosen = {}
    for k, lst in cmds.items():
        nxt = meas.get(k + 1)
        ua = nxt[2] if (applied_known and nxt is not None) else math.nan
        if math.isfinite(ua):
            best = min(lst, key=lambda c: abs(c[0] - ua))
            if abs(best[0] - ua) > 1e-9 * max(1.0, abs(ua)):
                replaced += 1
            chosen[k] = (ua, best[1])
        else:
            chosen[k] = lst[0]
    return chosen, double, replaced


def _disturbance_by_sample(ser, sel, origin, te):
    """{k: (d, η)} from the rgpc layout's disturbance windows (the first value per sample)."""
    dist = {}
    if not ser.stamp:
        return dist
    ds, _dl = ser.arrays(sel)
    dk, _ = _place_stamped(ds, origin, te) if len(ds) else (np.zeros(0, int), None)
    for k, i in zip(dk.tolist(), np.flatnonzero(sel).tolist()):
        for j, pair in enumerate(ser.values[i]):
            dist.setdefault(k + j, pair)
    return dist


def _signals(ks, meas, chosen, ref, dist, mp, k_t, te):
    """The run's :class:`Signals` at the samples ``ks`` (time k_t·Te), and where its
    reference came from: the mapping's reference topic, the command's position, or none."""
    keys = ks.tolist()
    ym = np.array([meas[k][0] for k in keys])
    yt = np.array([meas[k][1] for k in keys])
    y = yt if np.all(np.isfinite(yt)) else ym
    u = np.array([chosen[k][0] for k in keys])
    if ref is not None:
        w = np.array([ref.get(k, math.nan) for k in keys])
        ref_src = str(mp.reference)
    else:
        w = np.array([math.nan if chosen[k][1] is None else chosen[k][1] for k in keys])
        ref_src = f'{mp.command.topic} position' if np.isfinite(w).any() else 'none'
    d = np.array([dist.get(k, (0.0, 0.0))[0] for k in keys])
    eta = np.array([dist.get(k, (0.0, 0.0))[1] for k in keys])
    return Signals(t=k_t * te, w=w, y=y, ym=ym, u=u, d=d, eta=eta), ref_src


def _counts(mp, series):
    """Messages read per topic of the mapping."""
    out = {}
    for role in ('measurement', 'command', 'reference'):
        src = getattr(mp, role)
        if src is not None:
            out[src.topic] = out.get(src.topic, 0) + len(series[role].stamp)
    return out


def _lost_in(metadata):
    """messages_lost from the rosbag2 metadata record (None when the recorder did not say)."""
    import yaml
    try:
        bag = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        return int(bag['rosbag2_bagfile_information']['custom_data']['messages_lost'])
    except (KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def compare_runs(a, b):
    """Metric-by-metric comparison {metric: (a, b, b − a)}."""
    ma, mb = a.metrics(), b.metrics()
    return {k: (ma[k], mb.get(k), None if ma[k] is None or mb.get(k) is None
                else mb[k] - ma[k]) for k in ma}

"""Rebuild a run's signals and Table 1 metrics from an MCAP recording alone (no ROS).

The loop's topics are decoded with ``mcap_ros2`` from the schemas stored in the file; the
scenario times come from the ``rgpc`` metadata record written by the recorder.  A run may have
gaps (real time: a sample whose measurement or command is not in the file): the signals hold
the samples that have both, indexed by their sample time, and :attr:`Run.missing` names the
others (:meth:`Run.gap_text`), so every figure and claim can say how many samples it used.
"""

import json

import numpy as np

from ..interface import (COMMAND, D_NAME, DIAGNOSTICS, DISTURBANCE, ETA_NAME, MEASUREMENT,
                         Y_MEASURED, Y_TRUE, sample_of)
from .config import validate
from .design import scenario_from
from .errors import RgpcError
from .recording import read_messages
from .simulate import Signals, table1_metrics

__all__ = ['Run', 'load_run', 'compare_runs']


class Run:
    """A recording read back: ``signals``, ``scenario``, ``params``, ``law``, ``note``."""

    def __init__(self, path, signals, scenario, params, law, note, counts, switches,
                 missing=None, expected=None, lost=None):
        self.path, self.signals, self.scenario = path, signals, scenario
        self.params, self.law, self.note, self.counts = params, law, note, counts
        self.switches = switches
        #: topic ('measurement', 'command') → sample indices k absent from the file
        self.missing = missing or {}
        #: samples the run should have (0 … expected − 1)
        self.expected = expected if expected is not None else len(signals.t)
        #: messages the recorder's middleware reported lost (None: not recorded)
        self.lost = lost

    @property
    def samples(self):
        """Samples with both measurement and command (what the signals hold)."""
        return int(len(self.signals.t))

    @property
    def complete(self):
        return self.samples == self.expected and not self.note

    def gap_text(self):
        """The gaps in words: 'none', or per topic how many samples and which k."""
        parts = []
        for topic, ks in self.missing.items():
            if ks:
                parts.append(f'{topic}: {len(ks)} missing (k {_ranges(ks)})')
        if self.lost:
            parts.append(f'{self.lost} messages reported lost by the recorder')
        return '; '.join(parts) if parts else 'none'

    def metrics(self):
        return table1_metrics(self.signals, self.scenario)


def _ranges(ks, limit=8):
    """[3, 4, 5, 9] → '3–5, 9' (at most ``limit`` ranges, then '…')."""
    ks = sorted(ks)
    out, start, prev = [], ks[0], ks[0]
    for k in ks[1:] + [None]:
        if k is not None and k == prev + 1:
            prev = k
            continue
        out.append(f'{start}' if start == prev else f'{start}–{prev}')
        if k is not None:
            start = prev = k
    return ', '.join(out[:limit]) + (', …' if len(out) > limit else '')


def _decoders(result):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    fac = DecoderFactory()
    out = {}
    for i, (name, text) in enumerate(result.schemas.items()):
        out[name] = fac.decoder_for('cdr', Schema(id=i + 1, name=name, encoding='ros2msg',
                                                  data=text.encode('utf-8')))
    return out


def load_run(path):
    """Read a recording; RgpcError when it lacks the loop's topics."""
    res = read_messages(path)
    dec = _decoders(res)
    meta = res.metadata.get('rgpc', {})
    try:
        params = validate(json.loads(meta.get('params', '{}')), strict=False)
    except (ValueError, RgpcError) as exc:
        raise RgpcError(f'{path}: the run parameters in the recording are unreadable '
                        f'({exc})') from exc
    te = params['plant.te']
    meas, cmd, dist = {}, {}, {}
    counts = {}
    laws_seen = []
    for topic, schema, log_ns, pub_ns, data in res.messages:
        counts[topic] = counts.get(topic, 0) + 1
        if topic not in (MEASUREMENT, COMMAND, DISTURBANCE, DIAGNOSTICS):
            continue
        msg = dec[schema](data)
        if topic == DIAGNOSTICS:
            for st in msg.status:
                vals = {kv.key: kv.value for kv in st.values}
                if 'law' in vals and (not laws_seen or laws_seen[-1] != vals['law']):
                    laws_seen.append(vals['law'])
            continue
        k = sample_of(msg.header.stamp, te)
        vals = dict(zip(msg.name, msg.position))
        if topic == MEASUREMENT:
            meas[k] = (vals.get(Y_MEASURED, np.nan), vals.get(Y_TRUE, np.nan))
        elif topic == COMMAND:
            cmd[k] = (msg.position[0] if len(msg.position) else np.nan,
                      msg.effort[0] if len(msg.effort) else np.nan)
        else:                          # a window: (d, η) of samples k, k + 1, …
            pos = list(msg.position)
            for i in range(min(len(msg.name), len(pos)) // 2):
                pair = dict(zip(msg.name[2 * i:2 * i + 2], pos[2 * i:2 * i + 2]))
                dist[k + i] = (pair.get(D_NAME, 0.0), pair.get(ETA_NAME, 0.0))
    ks = sorted(k for k in meas if k in cmd)
    planned = int(round(params['scenario.duration'] / te)) + 1
    expected = max([planned] + [k + 1 for k in list(meas) + list(cmd)])
    missing = {'measurement': [k for k in range(expected) if k not in meas],
               'command': [k for k in range(expected) if k not in cmd]}
    lost = _lost_in(res.metadata)
    if not ks:
        raise RgpcError(f'{path}: no matching measurement/command samples in the recording '
                        f'({res.note or "topics: " + ", ".join(sorted(counts))})')
    ks = np.array(ks)
    ym = np.array([meas[k][0] for k in ks])
    y = np.array([meas[k][1] for k in ks])
    w = np.array([cmd[k][0] for k in ks])
    u = np.array([cmd[k][1] for k in ks])
    d = np.array([dist.get(k, (0.0, 0.0))[0] for k in ks])
    eta = np.array([dist.get(k, (0.0, 0.0))[1] for k in ks])
    sig = Signals(t=ks * te, w=w, y=y, ym=ym, u=u, d=d, eta=eta)
    law = meta.get('law') or (laws_seen[0] if laws_seen else '')
    return Run(path, sig, scenario_from(params), params, law, res.note, counts, laws_seen[1:],
               missing=missing, expected=expected, lost=lost)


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

"""Rebuild a run's signals and Table 1 metrics from an MCAP recording alone (no ROS).

The loop's topics are decoded with ``mcap_ros2`` from the schemas stored in the file; the
scenario times come from the ``rgpc`` metadata record written by the recorder.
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

    def __init__(self, path, signals, scenario, params, law, note, counts, switches):
        self.path, self.signals, self.scenario = path, signals, scenario
        self.params, self.law, self.note, self.counts = params, law, note, counts
        self.switches = switches

    def metrics(self):
        return table1_metrics(self.signals, self.scenario)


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
    return Run(path, sig, scenario_from(params), params, law, res.note, counts, laws_seen[1:])


def compare_runs(a, b):
    """Metric-by-metric comparison {metric: (a, b, b − a)}."""
    ma, mb = a.metrics(), b.metrics()
    return {k: (ma[k], mb.get(k), None if ma[k] is None or mb.get(k) is None
                else mb[k] - ma[k]) for k in ma}

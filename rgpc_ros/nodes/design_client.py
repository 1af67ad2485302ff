"""A controller's side of the design service: the laws fetched from /rgpc/get_law, the
announcements on /rgpc/design read defensively, every retry bounded.

The laws are fetched at configure and again whenever the design server announces a design
whose identity (``design_id``: content hash and the server's start time) differs from the one
loaded, whatever the version counter says (a restarted server counts from 1 again).  An
announcement is read defensively (:func:`rgpc_ros.validation.design_announcement`: size,
nesting depth, schema); a refused one is counted (``refused.design.<reason>``) and logged.  A
design_id the service does not serve is fetched at most DESIGN_FETCH_TRIES times,
DESIGN_RECHECK s apart, then ignored until another one is announced; fetches after a failed
one wait twice as long each time (from RETRY_FIRST up to ``retry_max``), so a flood of forged
announcements cannot make the controller hammer the service.  The verdict served with each
law (JSON text) is kept, logged once per design and law, and reported on diagnostics.
"""

import json
import math
import time

from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import String

from .. import validation
from ..core.laws import LAW_NAMES, spec_names, specs_from_values, verdict_name
from ..core.verify import verdict_text
from ..interface import DESIGN, GET_LAW
from .qos import LATCHED_QOS

__all__ = ['DesignClient', 'RETRY_FIRST', 'DESIGN_FETCH_TRIES', 'DESIGN_RECHECK']

#: first wait [s] before retrying the design service (doubles up to ``retry_max``)
RETRY_FIRST = 0.1
#: fetches of an announced design_id the service does not serve before it is ignored, and the
#: wall seconds between them (a genuine announcement may run ahead of the service)
DESIGN_FETCH_TRIES, DESIGN_RECHECK = 2, 1.0
#: the verdict's entries a controller reports on its diagnostics (as ``verdict.<key>``)
VERDICT_KEYS = ('spec_met', 'mixed_peak', 'gain_margin_db', 'phase_margin_deg',
                'modulus_margin', 'disk_margin', 'disk_gain_margin_db', 'disk_phase_margin_deg')


class DesignClient:
    """The design service as one controller sees it (module docstring).

    ``node``: the controller (its client, subscription and logger are made on it);
    ``refusals``: its :class:`rgpc_ros.validation.Refusals`; ``has_laws()``: whether laws are
    loaded; ``on_laws(specs)``: called with law → runtime spec of every fetched design;
    ``retry_max``: the longest wait between retries [s].  Fetches only while :attr:`enabled`
    (a configured controller)."""

    def __init__(self, node, refusals, has_laws, on_laws, retry_max):
        self._node, self._refusals = node, refusals
        self._has_laws, self._on_laws = has_laws, on_laws
        self.retry_max = float(retry_max)
        self.enabled = False
        self.version = 0
        self.design_id = ''            #: identity of the loaded design (survives restarts)
        self.verdicts = {}             #: law → verdict served with the design (JSON-decoded)
        self.fetches = 0               #: calls made to the design service
        self._verdict_logged = None    # (design_id, law) whose verdict was logged
        self._retry = RETRY_FIRST
        self._fetching = False
        self._next_fetch = 0.0
        self._last_fetch = -math.inf
        self._wanted_id = None         # identity last announced on /rgpc/design
        self._wanted_tries = 0         # fetches that did not get it
        self._ignored_id = None        # an announced identity the service did not serve
        self._cli = node.create_client(GetParameters, GET_LAW)
        node.create_subscription(String, DESIGN, self._on_announcement, LATCHED_QOS, raw=True)

    def start(self):
        """Fetch now (configure)."""
        self.enabled, self._next_fetch = True, 0.0

    def reset(self):
        """Stop fetching and forget the design (cleanup)."""
        self.enabled = False
        self.design_id, self.version, self.verdicts = '', 0, {}
        self._verdict_logged = None

    def wanted(self):
        """Whether a fetch is due: no laws yet, or another design announced."""
        return self.enabled and (not self._has_laws() or (
            self._wanted_id is not None and
            self._wanted_id not in (self.design_id, self._ignored_id)))

    def poll(self, now):
        """Fetch when one is due and the last wait is over (``now``: monotonic seconds)."""
        if not self.wanted() or self._fetching or now < self._next_fetch:
            return
        if not self._cli.service_is_ready():
            self._node.get_logger().info(f'waiting for the design service {GET_LAW} '
                                         f'(retry in {self._retry:.1f} s)',
                                         throttle_duration_sec=5.0)
            self._next_fetch = now + self._retry
            self._retry = min(self.retry_max, self._retry * 2)
            return
        names = ['version', 'design_id'] + spec_names() + [verdict_name(n) for n in LAW_NAMES]
        self._fetching = True
        self._last_fetch = time.monotonic()
        self.fetches += 1
        fut = self._cli.call_async(GetParameters.Request(names=names))
        fut.add_done_callback(lambda f: self._on_reply(names, f))

    def _on_reply(self, names, fut):
        self._fetching = False
        log = self._node.get_logger()
        try:
            values = [parameter_value_to_python(v) for v in fut.result().values]
        except Exception as exc:  # noqa: BLE001 - service died mid-call
            log.warning(f'design service call failed: {exc}')
            self._next_fetch = time.monotonic() + self._retry
            return
        got = dict(zip(names, values))
        specs = specs_from_values(got)
        if not specs:
            log.info('design service has no laws yet', throttle_duration_sec=5.0)
            self._next_fetch = time.monotonic() + self._retry
            return
        self.version = int(got.get('version') or 0)
        self.design_id = str(got.get('design_id') or '')
        log.info(f'loaded design {self.version} ({self.design_id}): {", ".join(specs)}')
        self.verdicts = {}
        for n in LAW_NAMES:
            text = got.get(verdict_name(n))
            if isinstance(text, str):
                try:
                    self.verdicts[n] = json.loads(text)
                except ValueError:
                    pass
        self._on_laws(specs)
        self._after_fetch()

    def _after_fetch(self):
        """After a fetch that loaded laws: done when it got the announced design; else one
        more try DESIGN_RECHECK s later (re-designed meanwhile), then the announced id is
        ignored until another one comes (one the service does not serve: a forged or stale
        announcement).  A fetch that did not get what was announced doubles the wait before
        any next fetch (up to ``retry_max``)."""
        if not self.wanted():
            self._retry, self._wanted_tries = RETRY_FIRST, 0
            return
        self._wanted_tries += 1
        self._retry = min(self.retry_max, self._retry * 2)
        if self._wanted_tries < DESIGN_FETCH_TRIES:
            wait = max(DESIGN_RECHECK, self._retry)
            self._next_fetch = time.monotonic() + wait
            self._node.get_logger().info(
                f'design {self._wanted_id} announced, {GET_LAW} serves {self.design_id}: '
                f'fetching again in {wait:.1f} s')
            return
        self._ignored_id = self._wanted_id
        self._refused(validation.Refused(
            'not_served', f'design {self._wanted_id} was announced but {GET_LAW} serves '
            f'{self.design_id} ({DESIGN_FETCH_TRIES} fetches): ignored until another '
            'announcement'))

    def _refused(self, exc):
        line = self._refusals.refuse('design', exc)
        if line:
            self._node.get_logger().warning(line)

    def _on_announcement(self, data):
        """An announcement on /rgpc/design (raw CDR of a std_msgs/String): read defensively
        (size before decoding, then depth and schema), refused ones counted and logged."""
        try:
            if len(data) > validation.DESIGN_MAX_BYTES + 16:
                raise validation.Refused('too_large', f'announcement of {len(data)} bytes, '
                                         f'more than {validation.DESIGN_MAX_BYTES}')
            try:
                text = deserialize_message(bytes(data), String).data
            except Exception:  # noqa: BLE001 - not a String's CDR
                raise validation.Refused('not_json', f'announcement of {len(data)} bytes is '
                                         'not a std_msgs/String') from None
            wanted = validation.design_announcement(text)
        except validation.Refused as exc:
            self._refused(exc)
            return
        if wanted == self._wanted_id:
            return                     # said again (a latched copy, a second server)
        self._wanted_id, self._wanted_tries = wanted, 0
        if self.wanted():              # fetch now, or after the backoff of a failed fetch
            self._next_fetch = max(time.monotonic(), self._last_fetch + self._retry) \
                if self._retry > RETRY_FIRST else 0.0

    # -- the verdicts served with the laws -------------------------------------------------
    def log_verdict(self, law):
        """Log the verdict of ``law`` once per design and law (what an engineer checks before
        activating a law on a rig), while enabled."""
        v = self.verdicts.get(law)
        key = (self.design_id, law)
        if v is None or not self.enabled or key == self._verdict_logged:
            return
        self._verdict_logged = key
        log = self._node.get_logger()
        (log.info if v.get('spec_met') else log.warning)(f'verdict of {law}: {verdict_text(v)}')
        for w in v.get('warnings', []):
            log.warning(f'verdict of {law}: {w}')

    def verdict_values(self, law):
        """The diagnostics' ``verdict.<key>`` entries of ``law`` ({} without a verdict)."""
        v = self.verdicts.get(law)
        return {f'verdict.{k}': v.get(k) for k in VERDICT_KEYS} if v else {}

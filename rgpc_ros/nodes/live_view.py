"""live_view_node: the running loop in Foxglove or Lichtblick, over the Foxglove WebSocket
protocol (doc/live-view.md; the server is :mod:`rgpc_ros.live`).

Every topic of the graph whose name matches one of the ``topics`` regexes (whole name, as
foxglove_bridge's ``topic_whitelist``) becomes a channel: encoding ``cdr``, schema ``ros2msg``
with the recorder's schema text (:func:`rgpc_ros.io.recording.message_definition`), the
messages forwarded as received, timestamped with the loop's time (:mod:`rgpc_ros.io.loop_time`,
also sent as the ``time`` capability).  The subscriptions are best-effort (the design's is
transient local): a slow viewer can never make a loop publisher wait.

Parameters of the nodes in ``parameter_nodes`` are served foxglove_bridge-style as
``/node.parameter`` (``/controller.law``, ``/design_server.gpc.lambda``) through each node's own
parameter services, so a set goes through that node's validation and a refused value comes
back as a status warning with the node's reason.

Its own diagnostics (``rgpc/live_view`` on /rgpc/diagnostics, every second): viewers connected,
frames sent, frames dropped for a viewer whose backlog was full (level OK: a slow viewer is
not a fault of the loop).
"""

import asyncio
import base64
import re

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import ParameterType, ParameterValue

from ..io.loop_time import LoopClock
from ..io.recording import RecordingError, message_definition
from ..interface import DIAGNOSTICS, LATCHED_TOPICS
from ..live import DEFAULT_ADDRESS, DEFAULT_BACKLOG, DEFAULT_PORT, LiveServer
from . import parameters, runtime
from .qos import LATCHED_QOS, LOOP_QOS
from .recorder import msg_class

__all__ = ['LiveViewNode', 'NODE_NAME', 'ParameterBridge', 'VIEW_QOS', 'start_in_thread', 'main']

#: the live view's subscriptions: best effort, so a reliable loop writer never waits for it
VIEW_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                      history=HistoryPolicy.KEEP_LAST)
#: the node's default name (what a plant told to wait for the live view names)
NODE_NAME = 'live_view'
#: wall seconds between two looks at the graph for new topics
DISCOVERY_PERIOD = 1.0
#: wall seconds between two diagnostics messages
DIAGNOSTICS_PERIOD = 1.0
#: ParameterType → ws-protocol ``type`` hint of the value (only the ones the spec has)
_TYPE_HINT = {ParameterType.PARAMETER_DOUBLE: 'float64',
              ParameterType.PARAMETER_DOUBLE_ARRAY: 'float64_array',
              ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array'}
_FIELD = {ParameterType.PARAMETER_BOOL: 'bool_value',
          ParameterType.PARAMETER_INTEGER: 'integer_value',
          ParameterType.PARAMETER_DOUBLE: 'double_value',
          ParameterType.PARAMETER_STRING: 'string_value',
          ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
          ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
          ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
          ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
          ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}
_TYPE_WORD = {ParameterType.PARAMETER_BOOL: 'a boolean', ParameterType.PARAMETER_INTEGER:
              'an integer', ParameterType.PARAMETER_DOUBLE: 'a number',
              ParameterType.PARAMETER_STRING: 'a string', ParameterType.PARAMETER_BYTE_ARRAY:
              'base64 bytes', ParameterType.PARAMETER_BOOL_ARRAY: 'a list of booleans',
              ParameterType.PARAMETER_INTEGER_ARRAY: 'a list of integers',
              ParameterType.PARAMETER_DOUBLE_ARRAY: 'a list of numbers',
              ParameterType.PARAMETER_STRING_ARRAY: 'a list of strings'}


def split_name(name):
    """'/controller.law' → ('/controller', 'law'); ValueError for a name without both."""
    node, dot, param = str(name).partition('.')
    if not dot or not node.startswith('/') or not param:
        raise ValueError(f'{name!r} is not /node.parameter')
    return node, param


def to_json(value):
    """rcl_interfaces ParameterValue → (JSON value, ws-protocol type hint or None); None
    for a parameter that is not set."""
    t = value.type
    if t == ParameterType.PARAMETER_NOT_SET or t not in _FIELD:
        return None
    v = getattr(value, _FIELD[t])
    if t == ParameterType.PARAMETER_BYTE_ARRAY:
        return base64.b64encode(bytes(b[0] if isinstance(b, bytes) else b for b in v)
                                ).decode('ascii'), 'byte_array'
    if t in (ParameterType.PARAMETER_DOUBLE_ARRAY, ParameterType.PARAMETER_INTEGER_ARRAY,
             ParameterType.PARAMETER_BOOL_ARRAY, ParameterType.PARAMETER_STRING_ARRAY):
        v = list(v)
    return v, _TYPE_HINT.get(t)


def from_json(value, ptype, hint=None):
    """A JSON value as a ParameterValue of type ``ptype`` (the parameter's current type; NOT_SET:
    taken from the value and the ws-protocol ``hint``); ValueError saying what was expected."""
    if ptype == ParameterType.PARAMETER_NOT_SET:
        ptype = _guess_type(value, hint)
    pv = ParameterValue(type=ptype)

    def fail():
        raise ValueError(f'expects {_TYPE_WORD.get(ptype, "a value")}, got {value!r}')

    def number(x, integer):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            fail()
        if integer:
            if float(x) != int(x):
                fail()
            return int(x)
        return float(x)

    scalar = {ParameterType.PARAMETER_BOOL: lambda x: x if isinstance(x, bool) else fail(),
              ParameterType.PARAMETER_INTEGER: lambda x: number(x, True),
              ParameterType.PARAMETER_DOUBLE: lambda x: number(x, False),
              ParameterType.PARAMETER_STRING: lambda x: x if isinstance(x, str) else fail()}
    element = {ParameterType.PARAMETER_BOOL_ARRAY: ParameterType.PARAMETER_BOOL,
               ParameterType.PARAMETER_INTEGER_ARRAY: ParameterType.PARAMETER_INTEGER,
               ParameterType.PARAMETER_DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE,
               ParameterType.PARAMETER_STRING_ARRAY: ParameterType.PARAMETER_STRING}
    if ptype in scalar:
        setattr(pv, _FIELD[ptype], scalar[ptype](value))
    elif ptype in element:
        if not isinstance(value, list):
            fail()
        setattr(pv, _FIELD[ptype], [scalar[element[ptype]](x) for x in value])
    elif ptype == ParameterType.PARAMETER_BYTE_ARRAY:
        try:
            raw = base64.b64decode(str(value), validate=True)
        except ValueError:
            fail()
        pv.byte_array_value = [bytes([b]) for b in raw]
    else:
        fail()
    return pv


def _guess_type(value, hint):
    if hint == 'float64':
        return ParameterType.PARAMETER_DOUBLE
    if hint == 'float64_array':
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    if hint == 'byte_array':
        return ParameterType.PARAMETER_BYTE_ARRAY
    kinds = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    if isinstance(value, list) and value:
        arrays = {bool: ParameterType.PARAMETER_BOOL_ARRAY,
                  int: ParameterType.PARAMETER_INTEGER_ARRAY,
                  float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                  str: ParameterType.PARAMETER_STRING_ARRAY}
        return arrays.get(type(value[0]), ParameterType.PARAMETER_NOT_SET)
    return kinds.get(type(value), ParameterType.PARAMETER_NOT_SET)


class ParameterBridge:
    """The live server's parameter source (:mod:`rgpc_ros.live`): ``/node.param`` names over
    the parameter services of the nodes in ``node_names``, through rclpy's
    AsyncParameterClient (called from the server's thread, answered in the executor's)."""

    def __init__(self, node, node_names):
        from rclpy.parameter_client import AsyncParameterClient
        self.clients = {n if n.startswith('/') else '/' + n: AsyncParameterClient(node, n)
                        for n in node_names}

    async def get(self, names):
        if not names:
            return await self._get_all()
        out, by_node = [], {}
        for name in names:
            try:
                node, param = split_name(name)
            except ValueError:
                continue
            if node in self.clients:
                by_node.setdefault(node, []).append(param)
        for node, params in by_node.items():
            out += await self._values(node, params)
        return out

    async def set(self, params):
        refusals, names = [], []
        for p in params:
            name = p.get('name') if isinstance(p, dict) else None
            try:
                node, param = split_name(name)
                client = self._client(node)
                current = (await _wait(client.get_parameters([param]))).values
                ptype = current[0].type if current else ParameterType.PARAMETER_NOT_SET
                from rcl_interfaces.msg import Parameter as ParameterMsg
                msg = ParameterMsg(name=param, value=from_json(p.get('value'), ptype,
                                                               p.get('type')))
                result = (await _wait(client.set_parameters([msg]))).results[0]
                if not result.successful:
                    refusals.append(f'{name}: refused by {node}: {result.reason}')
            except (ValueError, LookupError) as exc:
                refusals.append(f'{name}: {exc}')
            names.append(name)
        return await self.get([n for n in names if isinstance(n, str)]), refusals

    def _client(self, node):
        client = self.clients.get(node)
        if client is None:
            raise LookupError(f'node {node} is not served (parameter_nodes: '
                              f'{", ".join(self.clients)})')
        if not client.services_are_ready():
            raise LookupError(f'node {node} is not running (no parameter services)')
        return client

    async def _values(self, node, params):
        try:
            client = self._client(node)
        except LookupError:
            return []
        got = (await _wait(client.get_parameters(params))).values
        out = []
        for param, value in zip(params, got):
            j = to_json(value)
            if j is not None:
                out.append(dict({'name': f'{node}.{param}', 'value': j[0]},
                                **({'type': j[1]} if j[1] else {})))
        return out

    async def _get_all(self):
        out = []
        for node in self.clients:
            try:
                client = self._client(node)
            except LookupError:
                continue
            names = list((await _wait(client.list_parameters())).result.names)
            out += await self._values(node, names)
        return out


async def _wait(rclpy_future):
    """Await an rclpy Future from the server's asyncio thread."""
    loop = asyncio.get_running_loop()
    done = loop.create_future()

    def transfer(f):
        def put():
            if not done.done():
                exc = f.exception()
                done.set_exception(exc) if exc else done.set_result(f.result())
        loop.call_soon_threadsafe(put)
    rclpy_future.add_done_callback(transfer)
    return await done


class LiveViewNode(Node):
    """See module docstring; ``port`` etc. may be given as keywords (parameter defaults)."""

    def __init__(self, name=NODE_NAME, port=DEFAULT_PORT, **kwargs):
        super().__init__(name, **kwargs)
        param = parameters.node_param
        port = int(param(self, 'port', int(port), 'TCP port of the Foxglove WebSocket server'))
        address = param(self, 'address', DEFAULT_ADDRESS, 'address to listen on (no '
                        'authentication: keep loopback unless the network is trusted)')
        patterns = param(self, 'topics', ['.*'], 'regexes: topics whose whole name matches '
                         'one are served (foxglove_bridge topic_whitelist)')
        try:
            self.patterns = [re.compile(p) for p in patterns]
        except re.error as exc:
            raise ValueError(f'topics: {exc.pattern!r} is not a regex ({exc})') from exc
        nodes = param(self, 'parameter_nodes', ['/controller', '/design_server'],
                      'nodes whose parameters are served as /node.parameter')
        backlog = int(param(self, 'backlog', DEFAULT_BACKLOG, 'frames queued per viewer; '
                            'beyond it the oldest are dropped (counted on diagnostics)'))
        self.clock = LoopClock()
        self.channels = {}             #: topic → (channel id, drives the loop clock)
        self._subs, self._skipped = {}, set()
        self.bridge = ParameterBridge(self, nodes)
        log = {'info': self.get_logger().info, 'warning': self.get_logger().warning}
        self.server = LiveServer(address, port, backlog, self.bridge,
                                 log=lambda level, text: log[level](text))
        self.server.start()            # LiveViewError (an RgpcError): one line, exit 2
        self.get_logger().info(
            f'Foxglove live view on ws://{address}:{self.server.port} '
            f'(subprotocols foxglove.sdk.v1 and foxglove.websocket.v1; no authentication'
            f'{", loopback only" if address.startswith("127.") else ""})')
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self._discover()
        self.create_timer(DISCOVERY_PERIOD, self._discover)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)

    def _discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.channels or topic in self._skipped or len(types) != 1 or \
                    not any(p.fullmatch(topic) for p in self.patterns):
                continue
            try:
                schema = message_definition(types[0])
                cls = msg_class(types[0])
            except (RecordingError, ImportError, AttributeError, ValueError) as exc:
                self._skipped.add(topic)
                self.get_logger().warning(f'{topic} not served: {exc}')
                continue
            cid = self.server.add_channel(topic, types[0], schema)
            drives = self.clock.drives(topic)
            self.channels[topic] = (cid, drives)
            latched = any(topic == t or topic.endswith(t) for t in LATCHED_TOPICS)
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, c=cid, t=topic, d=drives: self._on_msg(c, t, d, data),
                LATCHED_QOS if latched else VIEW_QOS, raw=True)

    def _on_msg(self, cid, topic, drives, data):
        now = self.clock.tag(topic, data, drives)
        if now is None:
            now = 0
        elif drives:
            self.server.set_time(now)
        self.server.publish(cid, data, now)

    def publish_diagnostics(self):
        s = self.server.stats
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name='rgpc/live_view',
                              hardware_id='live_view',
                              message=f'{s["clients"]} viewer(s) on port {self.server.port}')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in
                     {'port': self.server.port, 'viewers': s['clients'],
                      'channels': len(self.channels), 'frames_sent': s['sent'],
                      'frames_dropped': s['dropped']}.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(self.clock.now or 0,
                                                                1_000_000_000)
        self.pub_diag.publish(arr)

    def close(self):
        """Stop the server (idempotent): every viewer is disconnected."""
        self.server.stop()


def start_in_thread(port=DEFAULT_PORT):
    """A live view on a context and executor thread of its own (on the environment's domain),
    for a process that runs loops one after the other (``scripts/demo --live``).  Returns a
    function that stops it.  LiveViewError when the port cannot be had."""
    import threading
    import rclpy
    ctx = rclpy.Context()
    ctx.init()
    try:
        node = LiveViewNode(port=port, context=ctx)
    except BaseException:
        ctx.try_shutdown()
        raise
    ex = runtime.make_executor('events', ctx)
    ex.add_node(node)
    stop = threading.Event()
    thread = threading.Thread(target=runtime.spin_while_ok, args=(ex, stop.is_set, ctx),
                              name='live_view_spin', daemon=True)
    thread.start()

    def close():
        stop.set()
        thread.join(5)
        runtime.shutdown([node], ex)
        ctx.try_shutdown()
    return close


def main(args=None):
    """live_view_node [--ros-args -p port:=8765 -p topics:='[/rgpc/.*]' …]."""
    return runtime.run([LiveViewNode], args)


if __name__ == '__main__':
    import sys
    sys.exit(main())

"""A Foxglove WebSocket server for the live view (doc/live-view.md) — no rclpy here.

The protocol is foxglove/ws-protocol's ``docs/spec.md``: JSON ops (``serverInfo``, ``status``,
``advertise``, ``subscribe``/``unsubscribe``, ``getParameters``/``setParameters`` →
``parameterValues``) and binary frames (opcode 0x01 *message data*: subscription id u32,
timestamp u64 ns, payload; 0x02 *time*: timestamp u64 ns; little-endian).  It is served under
both subprotocols a viewer offers: ``foxglove.sdk.v1`` (Foxglove's current app and SDK) and
``foxglove.websocket.v1`` (Lichtblick, ``@foxglove/ws-protocol``); the ops are the same shape
in both.  The WebSocket layer is the ``websockets`` library (asyncio), in a thread of its own.

What the process that feeds it guarantees (:class:`LiveServer`):

* :meth:`LiveServer.publish` is cheap and never blocks the caller (a ROS callback): the frame
  goes into an inbox that the server's thread fans out to the clients subscribed to it;
* each client has a bounded backlog of ``backlog`` frames: a client that reads too slowly (or
  not at all) loses its oldest frames, counted per client (:attr:`LiveServer.stats`), and
  never delays the others or the feeder;
* control messages (server info, advertisements, parameter values, status) are never dropped;
* a viewer that answers no ping for 20 s is disconnected (``websockets``' keepalive), and
  closing waits at most 1 s for a viewer's closing handshake.

Parameters go through a *parameter source* given by the caller, an object with two
coroutines: ``get(names)`` → list of ``{'name', 'value'[, 'type']}`` (all parameters when
``names`` is empty), and ``set(params)`` → ``(values, refusals)``, the values after the set and
one line per refused parameter (sent back as a ``status`` warning with the reason).
"""

import asyncio
import collections
import json
import socket
import struct
import threading
import time
from dataclasses import dataclass

from .core.errors import RgpcError

__all__ = ['SUBPROTOCOLS', 'DEFAULT_PORT', 'DEFAULT_ADDRESS', 'DEFAULT_BACKLOG', 'OP_MESSAGE',
           'OP_TIME', 'Channel', 'LiveServer', 'LiveViewError', 'missing_library_hint']

#: the subprotocols served, in the order the server prefers them
SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
DEFAULT_PORT = 8765                #: foxglove_bridge's port
DEFAULT_ADDRESS = '127.0.0.1'      #: loopback: no authentication, so nothing beyond this host
DEFAULT_BACKLOG = 1000             #: frames queued per client before its oldest are dropped
OP_MESSAGE, OP_TIME = 0x01, 0x02   #: binary opcodes of message data and time
#: wall seconds between two time frames (the viewer's clock needs no more than that)
TIME_PERIOD = 0.05
#: kernel send buffer of a connection [bytes]: without a bound Linux lets it grow to
#: ``tcp_wmem``'s maximum (4 MiB, over a minute of the loop's data), which a stalled viewer would
#: fill before the backlog's bound ever applied; 64 KiB still carries ~6 MB/s at a 10 ms RTT
SEND_BUFFER = 64 * 1024
#: wall seconds a parameter request waits for the node that holds the parameters
PARAMETER_TIMEOUT = 5.0
_LEVEL_WARNING, _LEVEL_ERROR = 1, 2
_HEAD = struct.Struct('<BIQ')
_TIME = struct.Struct('<BQ')


class LiveViewError(RgpcError, RuntimeError):
    """The live view cannot start (port taken, library missing); the message says why."""


def missing_library_hint():
    """The one line said when the WebSocket library is not installed."""
    return ('the live view needs the Python package websockets: pip install "websockets>=13" '
            '(or pip install "rgpc_ros[live]"; on a ROS install: apt install python3-websockets)')


@dataclass(frozen=True)
class Channel:
    """One advertised channel: a topic with its encoding and schema (ws-protocol advertise)."""

    id: int
    topic: str
    schema_name: str
    schema: str
    encoding: str = 'cdr'
    schema_encoding: str = 'ros2msg'

    def advert(self):
        return {'id': self.id, 'topic': self.topic, 'encoding': self.encoding,
                'schemaName': self.schema_name, 'schema': self.schema,
                'schemaEncoding': self.schema_encoding}


class _Client:
    """One connection: its subscriptions, its control queue and its bounded data backlog."""

    def __init__(self, conn, backlog):
        self.conn = conn
        self.subscriptions = {}        #: subscription id → channel id
        self.by_channel = {}           #: channel id → subscription id
        self.control = collections.deque()
        self.data = collections.deque()
        self.backlog = backlog
        self.dropped = 0
        self.sent = 0
        self.wake = asyncio.Event()

    def queue_data(self, frame):
        if len(self.data) >= self.backlog:
            self.data.popleft()
            self.dropped += 1
        self.data.append(frame)
        self.wake.set()

    def queue_control(self, doc):
        self.control.append(json.dumps(doc))
        self.wake.set()


class LiveServer:
    """The server in a thread of its own; see the module docstring.

    ``port`` 0 picks a free port (:attr:`port` says which once started); ``parameters`` is the
    parameter source (None: no ``parameters`` capability); ``log(level, text)`` receives the
    server's log lines (level 'info' or 'warning')."""

    def __init__(self, address=DEFAULT_ADDRESS, port=DEFAULT_PORT, backlog=DEFAULT_BACKLOG,
                 parameters=None, name='rgpc_ros live view', log=None):
        if int(backlog) < 1:
            raise ValueError(f'backlog = {backlog}: must be at least 1 frame')
        if not 0 <= int(port) <= 65535:
            raise ValueError(f'port = {port}: must be 0 (any free port) … 65535')
        self.address, self.port, self.backlog = address, int(port), int(backlog)
        self.parameters, self.name = parameters, name
        self._log = log or (lambda level, text: None)
        self.channels = {}             #: channel id → Channel
        self._clients = set()
        self._inbox = collections.deque()
        self._woken = False
        self._time_ns = None
        self._time_sent_ns, self._time_sent_at = None, 0.0
        self._gone = {'dropped': 0, 'sent': 0}   # counts of clients that have left
        self._loop = self._thread = self._server = None
        self._stopped = None
        self._lock = threading.Lock()

    # -- the feeder's side (any thread) ------------------------------------------------------
    def start(self):
        """Listen; returns once the port is bound.  LiveViewError when it cannot be."""
        try:
            import websockets.asyncio.server  # noqa: F401
        except ImportError as exc:
            raise LiveViewError(missing_library_hint()) from exc
        ready, failure = threading.Event(), []
        self._thread = threading.Thread(target=self._run, args=(ready, failure),
                                        name='live_view', daemon=True)
        self._thread.start()
        ready.wait(30)
        if failure or self._loop is None:
            self._thread.join(5)
            raise LiveViewError(failure[0] if failure else
                                f'the server on {self.address}:{self.port} did not start')
        return self

    def stop(self):
        """Close every connection and the port (idempotent)."""
        loop, self._loop = self._loop, None
        if loop is None:
            return
        loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(10)

    def add_channel(self, topic, schema_name, schema, encoding='cdr', schema_encoding='ros2msg'):
        """Advertise a channel to every client (now and later ones); returns its id."""
        with self._lock:
            ch = Channel(len(self.channels) + 1, topic, schema_name, schema, encoding,
                         schema_encoding)
            self.channels[ch.id] = ch
        self._call(self._advertise, ch)
        return ch.id

    def publish(self, channel_id, data, timestamp_ns):
        """One message (already serialized, as received) on ``channel_id`` at
        ``timestamp_ns``; never blocks."""
        self._inbox.append((channel_id, int(timestamp_ns), data))
        if not self._woken:
            self._woken = True
            self._call(self._pump)

    def set_time(self, timestamp_ns):
        """The data source's current time (the ``time`` capability), sent at most every
        :data:`TIME_PERIOD` s."""
        self._time_ns = int(timestamp_ns)

    @property
    def stats(self):
        """{'clients', 'dropped', 'sent'}: connected clients, frames dropped for slow clients
        and frames sent, over every client since the start."""
        clients = list(self._clients)
        return {'clients': len(clients),
                'dropped': self._gone['dropped'] + sum(c.dropped for c in clients),
                'sent': self._gone['sent'] + sum(c.sent for c in clients)}

    def _call(self, fn, *args):
        loop = self._loop
        if loop is not None:
            try:
                loop.call_soon_threadsafe(fn, *args)
            except RuntimeError:       # the loop closed under us: stopping
                pass

    # -- the server's thread -----------------------------------------------------------------
    def _run(self, ready, failure):
        loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._main(ready, failure))
        finally:
            loop.close()
            ready.set()

    async def _main(self, ready, failure):
        from websockets.asyncio.server import serve
        self._stopped = asyncio.Event()
        try:
            server = await serve(self._serve, self.address, self.port,
                                 subprotocols=list(SUBPROTOCOLS),
                                 max_size=1 << 20, compression=None, close_timeout=1.0)
        except (OSError, OverflowError) as exc:
            failure.append(f'cannot listen on {self.address}:{self.port}: {exc.strerror or exc}')
            return
        self.port = server.sockets[0].getsockname()[1]
        self._loop = asyncio.get_running_loop()
        ready.set()
        try:
            await self._stopped.wait()
        finally:
            server.close()
            await server.wait_closed()

    def _server_info(self):
        caps = ['time'] + (['parameters'] if self.parameters is not None else [])
        return {'op': 'serverInfo', 'name': self.name, 'capabilities': caps,
                'supportedEncodings': [], 'metadata': {'subprotocols': ', '.join(SUBPROTOCOLS)},
                'sessionId': str(time.time_ns())}

    async def _serve(self, conn):
        from websockets.exceptions import ConnectionClosed
        sock = conn.transport.get_extra_info('socket')
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        client = _Client(conn, self.backlog)
        client.queue_control(self._server_info())
        with self._lock:
            adverts = [ch.advert() for ch in self.channels.values()]
        if adverts:
            client.queue_control({'op': 'advertise', 'channels': adverts})
        self._clients.add(client)
        peer = _peer(conn)
        self._log('info', f'viewer {peer} connected ({conn.subprotocol}); '
                          f'{len(self._clients)} connected')
        writer = asyncio.create_task(self._write(client))
        try:
            async for text in conn:
                if isinstance(text, str):
                    self._handle(client, text)
                else:
                    client.queue_control(_status(_LEVEL_ERROR, 'binary client messages are not '
                                                 'supported (no clientPublish/services)'))
        except ConnectionClosed:
            pass
        finally:
            writer.cancel()
            self._clients.discard(client)
            self._gone['dropped'] += client.dropped
            self._gone['sent'] += client.sent
            self._log('info', f'viewer {peer} left ({client.sent} frames sent, '
                              f'{client.dropped} dropped for a full backlog)')

    async def _write(self, client):
        from websockets.exceptions import ConnectionClosed
        try:
            while True:
                await client.wake.wait()
                client.wake.clear()
                while client.control or client.data:
                    if client.control:
                        await client.conn.send(client.control.popleft())
                    else:
                        await client.conn.send(client.data.popleft())
                        client.sent += 1
        except ConnectionClosed:
            pass

    def _advertise(self, ch):
        for c in self._clients:
            c.queue_control({'op': 'advertise', 'channels': [ch.advert()]})

    def _pump(self):
        self._woken = False
        inbox, clients = self._inbox, self._clients
        while inbox:
            cid, ts, data = inbox.popleft()
            for c in clients:
                sub = c.by_channel.get(cid)
                if sub is not None:
                    c.queue_data(_HEAD.pack(OP_MESSAGE, sub, ts) + data)
        now = time.monotonic()
        t = self._time_ns
        if t is not None and t != self._time_sent_ns and now - self._time_sent_at >= TIME_PERIOD:
            self._time_sent_ns, self._time_sent_at = t, now
            frame = _TIME.pack(OP_TIME, t)
            for c in clients:
                c.queue_data(frame)

    def _handle(self, client, text):
        try:
            msg = json.loads(text)
            op = msg['op']
        except (ValueError, KeyError, TypeError):
            client.queue_control(_status(_LEVEL_ERROR, f'not a JSON object with an op: '
                                                       f'{text[:80]!r}'))
            return
        try:
            if op == 'subscribe':
                self._subscribe(client, msg['subscriptions'])
            elif op == 'unsubscribe':
                for sid in msg['subscriptionIds']:
                    cid = client.subscriptions.pop(int(sid), None)
                    client.by_channel.pop(cid, None)
            elif op in ('getParameters', 'setParameters') and self.parameters is not None:
                asyncio.get_running_loop().create_task(self._parameters(client, op, msg))
            else:
                client.queue_control(_status(_LEVEL_WARNING, f'op {op!r} is not supported '
                                                             'by this server'))
        except (KeyError, TypeError, ValueError) as exc:
            client.queue_control(_status(_LEVEL_ERROR, f'{op}: malformed request ({exc!r})'))

    def _subscribe(self, client, subscriptions):
        for s in subscriptions:
            sid, cid = int(s['id']), int(s['channelId'])
            if cid not in self.channels:
                client.queue_control(_status(_LEVEL_WARNING, f'subscribe: no channel {cid}'))
            elif sid in client.subscriptions or cid in client.by_channel:
                client.queue_control(_status(_LEVEL_WARNING, f'subscribe: subscription {sid} '
                                             f'or channel {cid} already in use'))
            else:
                client.subscriptions[sid], client.by_channel[cid] = cid, sid

    async def _parameters(self, client, op, msg):
        rid = msg.get('id')
        try:
            if op == 'getParameters':
                values = await asyncio.wait_for(
                    self.parameters.get(list(msg.get('parameterNames') or [])),
                    PARAMETER_TIMEOUT)
                refusals = []
            else:
                values, refusals = await asyncio.wait_for(
                    self.parameters.set(list(msg['parameters'])), PARAMETER_TIMEOUT)
        except asyncio.TimeoutError:
            values, refusals = [], [f'{op}: no answer within {PARAMETER_TIMEOUT:g} s']
        except (KeyError, TypeError, ValueError) as exc:
            values, refusals = [], [f'{op}: {exc}']
        for line in refusals:
            client.queue_control(_status(_LEVEL_WARNING, line, rid))
        if rid is not None or op == 'getParameters':
            doc = {'op': 'parameterValues', 'parameters': values}
            if rid is not None:
                doc['id'] = rid
            client.queue_control(doc)


def _status(level, message, rid=None):
    doc = {'op': 'status', 'level': level, 'message': message}
    if rid is not None:
        doc['id'] = rid
    return doc


def _peer(conn):
    try:
        host, port = conn.remote_address[:2]
        return f'{host}:{port}'
    except (TypeError, ValueError):
        return '?'

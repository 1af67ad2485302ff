"""How a node process runs: executor, bounded spinning, start-up and clean shutdown.

rclpy's EventsExecutor.spin() does not return after shutdown on Jazzy (it keeps one core busy
and ignores SIGTERM, seen here), so everything here spins in bounded slices.
"""

import gc
import os
import time
import weakref

import rclpy
from rclpy.executors import ExternalShutdownException

from ..domains import (claim_domain_id, ensure_local_discovery, exit_if_security_unavailable,
                       release_domain_id)

__all__ = ['EXECUTORS', 'SPIN_SLICE', 'claimed_context', 'make_executor', 'spin_while_ok',
           'spin_until', 'stop_on_signals', 'ignore_signals_while_leaving', 'run', 'shutdown',
           'prepare_real_time', 'lock_memory']

#: executor kinds: rclpy's EventsExecutor (fastest here) or the single-threaded one
EXECUTORS = ('events', 'single_threaded')
#: longest time [s] one spin call may keep Python from noticing a shutdown or a deadline
SPIN_SLICE = 0.1
#: mlockall(2) flags (Linux) and the capability that lifts RLIMIT_MEMLOCK
MCL_CURRENT, MCL_FUTURE, CAP_IPC_LOCK = 1, 2, 14


def claimed_context():
    """An initialised rclpy context on a domain claimed for it alone
    (:func:`rgpc_ros.domains.claim_domain_id`) — for tests, benchmarks and anything else that
    runs loops side by side on one machine.

    The domain is given back when the context object is collected, not when it shuts down: a
    shut-down context's nodes stay in the DDS graph until they are destroyed or collected, and
    a process that claimed the domain next saw them as peers (a finished test's publisher on
    /rgpc/command was "another commander" to the next test's loop, which then never ran).
    """
    domain = claim_domain_id()
    ctx = rclpy.Context()
    ctx.init(domain_id=domain)
    weakref.finalize(ctx, release_domain_id, domain)
    return ctx


def make_executor(kind='events', context=None):
    """An executor of ``kind`` (see :data:`EXECUTORS`) on ``context``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single_threaded':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'executor {kind!r}: choose one of {", ".join(EXECUTORS)}')


def _shut_down_under_callback(context):
    # SIGTERM/Ctrl-C shut the context down under a running callback (its publish fails):
    # that is a shutdown, not an error.  Anything else is raised by the caller.
    return not rclpy.ok(context=context)


def spin_while_ok(executor, until=None, context=None):
    """Spin until the context shuts down (Ctrl-C, SIGTERM) or ``until()`` is true."""
    while rclpy.ok(context=context) and not (until and until()):
        try:
            executor.spin_once(timeout_sec=SPIN_SLICE)
        except Exception:  # noqa: BLE001
            if _shut_down_under_callback(context):
                break
            raise


def spin_until(executor, future, context=None, timeout=None, until=None):
    """Spin until ``future`` is done, the context shuts down, ``until()`` is true or
    ``timeout`` wall seconds pass; return whether the future is done.

    ``spin_until_future_complete`` keeps the EventsExecutor in its own loop (no return to
    Python per event): several times the rate of a spin_once loop.  It is called in slices of
    :data:`SPIN_SLICE` · 5 so that a shutdown is noticed.
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    while not future.done() and rclpy.ok(context=context) and not (until and until()):
        left = 5 * SPIN_SLICE if deadline is None else min(5 * SPIN_SLICE,
                                                           deadline - time.monotonic())
        if left <= 0:
            break
        try:
            executor.spin_until_future_complete(future, timeout_sec=left)
        except Exception:  # noqa: BLE001
            if _shut_down_under_callback(context):
                break
            raise
    return future.done()


def stop_on_signals():
    """Ctrl-C/SIGTERM handlers for a process that started rclpy without its own
    (``SignalHandlerOptions.NO``): the first signal only sets the returned flag (the process
    spins until it is set, then closes its files with the context still valid — no rosout
    error, nothing raised inside a callback); the second raises KeyboardInterrupt."""
    import signal
    stop = []

    def on_signal(signum, _frame):
        if stop:
            raise KeyboardInterrupt
        stop.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return stop


def ignore_signals_while_leaving():
    """From here on the process only closes and exits: Ctrl-C/SIGTERM are ignored.

    Without it a signal that comes while the process is already leaving (the recorder closing
    after the plant's run complete, just as a user or a script presses Ctrl-C) either raises
    KeyboardInterrupt in the middle of the teardown (a traceback, exit 1) or — once Python's
    finalization has put the default handlers back — kills the process, whose files are whole
    but whose exit code (−2) then says it failed.  The teardown is bounded (files closed,
    nodes destroyed, the context shut down); SIGKILL still ends it."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def run(node_factories, args=None, executor='events', until=None):
    """A node process: local discovery, rclpy without its own signal handler, the nodes, spin
    until Ctrl-C/SIGTERM (or ``until(nodes)``), let every node that has ``drain(executor)``
    take what has already arrived, then close and shut down with the context still valid (no
    rosout errors, nothing raised inside a callback).  A second Ctrl-C stops the drain at
    once; signals during the close are ignored (:func:`ignore_signals_while_leaving`).

    Returns the process's exit code: 0, 2 when a node refuses to start (a bad parameter —
    one of ours or one rclpy refuses, e.g. out of its descriptor's range —, an unreadable
    file: one line on stderr), or the largest ``exit_code`` of the nodes (a
    plant that gave up waiting for its peers says 1).  ``ROS_SECURITY_ENABLE=true`` on a Fast
    DDS without security plugins exits 2 with one line before rclpy starts
    (:func:`rgpc_ros.domains.security_unavailable`).  Every ``-p`` override on the command
    line that no node of the process declares is warned once
    (:func:`rgpc_ros.nodes.parameters.warn_unknown_overrides`)."""
    import sys
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions
    from ..core.errors import RgpcError
    from .parameters import warn_unknown_overrides
    exit_if_security_unavailable()
    ensure_local_discovery()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    nodes, ex, code = [], None, 0
    try:
        nodes = [f() for f in node_factories]
        warn_unknown_overrides(nodes, sys.argv if args is None else args)
        ex = make_executor(executor)
        for n in nodes:
            ex.add_node(n)
        spin_while_ok(ex, until=lambda: bool(stop) or bool(until and until(nodes)))
        for n in nodes:
            drain = getattr(n, 'drain', None)
            if drain is not None:
                drain(ex)
        code = max([getattr(n, 'exit_code', 0) for n in nodes] + [0])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RgpcError, ValueError, ParameterException) as exc:
        name = getattr(node_factories[min(len(nodes), len(node_factories) - 1)], '__name__',
                       'node')
        print(f'{name}: error: {exc}', file=sys.stderr)
        code = 2
    except Exception:  # noqa: BLE001
        if rclpy.ok():
            raise
        # SIGTERM/Ctrl-C while a node was still being built: a shutdown, not an error
    finally:
        ignore_signals_while_leaving()
        shutdown(nodes, ex)
        rclpy.try_shutdown()
    return code


def shutdown(nodes, executor=None):
    """Close (recorders finish their file), destroy every node, shut the executor down."""
    for n in nodes:
        close = getattr(n, 'close', None)
        if close:
            close()
        n.destroy_node()
    if executor is not None:
        executor.shutdown()


def prepare_real_time(priority=0):
    """Make this process fit for a real-time loop; returns a note for the log, or ''.

    * the garbage collector's view of everything allocated so far is frozen (``gc.freeze``:
      the designs, the node's tables) so a collection during the run only walks what the run
      allocates — a full collection of the start-up heap takes milliseconds;
    * ``priority`` > 0: every thread of the process (the executor's and the middleware's)
      gets SCHED_FIFO at that priority, with SCHED_RESET_ON_FORK so processes started later
      (the design worker) do not inherit it.  Needs CAP_SYS_NICE or an rtprio limit
      (``ulimit -r``); without it the note says so and the loop runs at normal priority;
    * ``priority`` > 0: the process's memory is locked (:func:`lock_memory`), or the note
      says why not.
    """
    gc.collect()
    gc.freeze()
    if priority <= 0:
        return ''
    policy = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
    try:
        for tid in os.listdir('/proc/self/task'):
            os.sched_setscheduler(int(tid), policy, os.sched_param(int(priority)))
        note = f'SCHED_FIFO priority {priority} for every thread of this process'
    except (OSError, ValueError) as exc:
        note = f'real-time priority {priority} not granted ({exc}): normal scheduling'
    return f'{note}; {lock_memory()}'


def _has_capability(bit):
    """Whether this process's effective capabilities hold ``bit`` (/proc/self/status)."""
    try:
        with open('/proc/self/status') as fh:
            for line in fh:
                if line.startswith('CapEff:'):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except OSError:
        pass
    return False


def lock_memory():
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page of this process is paged out or
    faulted in lazily during the run (rttest's advice for a real-time loop).  Only where it
    cannot make a later allocation fail: with CAP_IPC_LOCK or an unlimited
    RLIMIT_MEMLOCK (``ulimit -l unlimited``) — under a finite limit a locked process whose
    heap grows past it gets no memory at all.  Returns what was done, in words."""
    import ctypes
    import resource
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if not _has_capability(CAP_IPC_LOCK) and soft != resource.RLIM_INFINITY:
        return (f'memory not locked: RLIMIT_MEMLOCK is {soft // 1024} KiB (needs '
                '`ulimit -l unlimited` or CAP_IPC_LOCK)')
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return f'memory not locked: mlockall: {os.strerror(ctypes.get_errno())}'
    return 'memory locked (mlockall)'

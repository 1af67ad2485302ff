"""DDS discovery that stays on this machine, and ROS domain IDs that runs do not share.

Read by rclpy at ``rclpy.init`` / ``Context.init``, never at import: call
:func:`ensure_local_discovery` (node entry points) or :func:`claim_domain_id` (tests, the demo,
benchmarks) before that.  IDs are kept in 0–101: above 101, Fast DDS's ports reach Linux's
ephemeral port range and discovery fails now and then (ROS 2 docs, "The ROS_DOMAIN_ID").
No rclpy here.
"""

import fcntl
import gc
import os
import sys
import tempfile

__all__ = ['DEFAULT_DOMAIN_ID', 'MAX_DOMAIN_ID', 'ensure_local_discovery', 'claim_domain_id',
           'release_domain_id', 'security_unavailable', 'exit_if_security_unavailable']

#: domain of the node entry points when ROS_DOMAIN_ID is not set (README, "Discovery stays on
#: this machine")
DEFAULT_DOMAIN_ID = 42
#: highest domain ID whose DDS ports stay below Linux's ephemeral range
MAX_DOMAIN_ID = 101
_LOCK_DIR = os.path.join(tempfile.gettempdir(), 'rgpc_ros-domains')
_held = {}                     # domain id → open lock file (held until released or exit)


def ensure_local_discovery():
    """Keep discovery on this machine unless the user chose otherwise (values already in the
    environment win: that is how a multi-machine user opts out, see doc/ros-interface.md)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(DEFAULT_DOMAIN_ID))


def claim_domain_id():
    """A domain ID in 1–101 that no other rgpc_ros process on this machine holds.

    Each claim holds an advisory lock (``flock``) on a file per ID until
    :func:`release_domain_id` or the process ends, so concurrent test runs, demos and
    benchmarks never share a domain.  Domain 0 (every ROS install's default) and
    :data:`DEFAULT_DOMAIN_ID` (the node entry points') are never handed out.  Processes that
    are not rgpc_ros may still use the ID: the nodes are built to tolerate foreign traffic.
    Also sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST when unset.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.makedirs(_LOCK_DIR, exist_ok=True)
    for _ in range(2):
        domain = _claim_free()
        if domain is not None:
            return domain
        # contexts of this process that are garbage still hold theirs (runtime.claimed_context
        # gives a domain back when its context is collected)
        gc.collect()
    raise RuntimeError(f'every ROS domain ID in 1–{MAX_DOMAIN_ID} is held by another rgpc_ros '
                       f'process (locks in {_LOCK_DIR})')


def _claim_free():
    ids = [i for i in range(1, MAX_DOMAIN_ID + 1) if i != DEFAULT_DOMAIN_ID]
    start = os.getpid() % len(ids)
    for i in ids[start:] + ids[:start]:
        if i in _held:
            continue
        fh = open(os.path.join(_LOCK_DIR, f'{i}.lock'), 'w')
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _held[i] = fh
        return i
    return None


def release_domain_id(domain_id):
    """Give a claimed ID back (no-op for an ID this process does not hold)."""
    fh = _held.pop(domain_id, None)
    if fh is not None:
        fh.close()


#: rmw_fastrtps_shared_cpp carries this text only when its Fast DDS has no security plugins
#: (rmw_fastrtps_shared_cpp participant.cpp, compiled under ``#if !HAVE_SECURITY``)
_NO_SECURITY_TEXT = b"doesn't have the security libraries"
_RMW_SHARED_LIB = 'librmw_fastrtps_shared_cpp.so'


def _rmw_library_dirs():
    """Where a ROS install or the PyPI wheels keep their libraries, in rcl's search order."""
    dirs = [d for d in os.environ.get('LD_LIBRARY_PATH', '').split(os.pathsep) if d]
    dirs += [os.path.join(p, 'lib') for p in
             os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return dirs + [os.path.join(sys.prefix, 'lib')]


def security_unavailable(environ=None):
    """One line saying why secure DDS cannot run here, or None when it may.

    With ``ROS_SECURITY_ENABLE=true`` (rcl's exact test) and Fast DDS as the middleware, the
    Fast DDS of the PyPI wheels has no security plugins: rclpy then fails with an opaque
    ``RCLError`` (strategy Enforce, or a keystore given), or — strategy Permissive without a
    keystore — runs unsecured without a word.  Whether the Fast DDS at hand was built with
    security is read from its rmw library itself; a ROS install with sros2 (a Fast DDS built
    with ``-DSECURITY=ON``) or another middleware is left to rcl.  No rclpy here: call it
    before ``rclpy.init``.
    """
    env = os.environ if environ is None else environ
    if env.get('ROS_SECURITY_ENABLE') != 'true':
        return None
    rmw = env.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if not rmw.startswith('rmw_fastrtps'):
        return None
    for d in _rmw_library_dirs():
        path = os.path.join(d, _RMW_SHARED_LIB)
        try:
            with open(path, 'rb') as fh:
                built_without = _NO_SECURITY_TEXT in fh.read()
        except OSError:
            continue
        if not built_without:
            return None
        return ('ROS_SECURITY_ENABLE=true, but this Fast DDS (' + path + ') was built without '
                'security plugins (the PyPI wheels are): secure DDS needs a ROS 2 install with '
                'sros2 or a Fast DDS built with -DSECURITY=ON; unset ROS_SECURITY_ENABLE to run '
                'unsecured')
    return None


def exit_if_security_unavailable(prog=None):
    """Entry points, before ``rclpy.init``: the line of :func:`security_unavailable` on
    stderr and exit code 2 — instead of rclpy's opaque error or a silently unsecured run."""
    why = security_unavailable()
    if why is not None:
        prog = prog or os.path.basename(sys.argv[0] or 'rgpc_ros')
        print(f'{prog}: error: {why}', file=sys.stderr)
        raise SystemExit(2)

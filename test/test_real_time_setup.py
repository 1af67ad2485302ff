"""What ``realtime_priority`` > 0 does to a node process (runtime.prepare_real_time): SCHED_FIFO
for every thread and the memory locked, each said in the note — and where the process may
not, it runs on and the note says why.  Each case in a process of its own (the scheduling
class and the memory lock are the process's), as the plant and the controller run."""

import os
import resource
import shutil
import subprocess
import sys

import pytest

from process_helpers import ROOT

pytestmark = [pytest.mark.timeout(60),
              pytest.mark.skipif(os.geteuid() != 0, reason='needs root: SCHED_FIFO, '
                                 'mlockall and dropping a capability are what is tested')]

PROBE = '''
import os
from rgpc_ros.nodes import runtime
print(runtime.prepare_real_time(5))
status = dict(l.split(':', 1) for l in open('/proc/self/status') if ':' in l)
print('VmLck', status['VmLck'].strip())
print('policy', os.sched_getscheduler(0) & 0xff == os.SCHED_FIFO)
'''


def _probe(prefix=()):
    out = subprocess.run([*prefix, sys.executable, '-c', PROBE], cwd=ROOT, capture_output=True,
                         text=True, timeout=50)
    assert out.returncode == 0, out.stderr[-2000:]
    note, lck, policy = out.stdout.strip().splitlines()[-3:]
    return note, int(lck.split()[1]), policy == 'policy True'


def test_priority_and_locked_memory_where_permitted():
    note, locked_kib, fifo = _probe()
    assert 'SCHED_FIFO priority 5' in note and 'memory locked (mlockall)' in note, note
    assert fifo
    assert locked_kib > 10_000, locked_kib        # the interpreter, numpy, rclpy: tens of MB


@pytest.mark.skipif(shutil.which('capsh') is None, reason='capsh (libcap) not installed')
def test_without_cap_ipc_lock_under_a_finite_limit_the_memory_is_not_locked_and_said():
    """Locked under a finite RLIMIT_MEMLOCK, a process whose heap grows past the limit gets no
    memory at all: it is not locked, and the note says what to change."""
    if resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY:
        pytest.skip('RLIMIT_MEMLOCK is unlimited here: the lock is taken without the capability')
    # capsh runs bash with what follows "--": bash execs the probe without the capability
    note, locked_kib, fifo = _probe(['capsh', '--drop=cap_ipc_lock', '--', '-c',
                                     'exec "$0" "$@"'])
    assert 'memory not locked: RLIMIT_MEMLOCK is' in note and 'ulimit -l unlimited' in note, note
    assert locked_kib == 0 and fifo

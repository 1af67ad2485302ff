"""Foxglove's own TypeScript readers for the tests: ``@mcap/core`` (indexed reader),
``@foxglove/rosmsg`` 5 (ros2msg parser, exact dependency names) and
``@foxglove/rosmsg2-serialization`` (CDR), installed once with npm into a cache directory
(``$RGPC_NODE_CACHE`` or ``~/.cache/rgpc_ros/foxglove-readers``) and run by
``foxglove_read.mjs``.  A test using them is skipped, with the reason, only when node or npm
is not installed; a failed install fails the test."""

import fcntl
import json
import os
import shutil
import subprocess

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGES = ['@mcap/core@2.2.2', '@mcap/support@1.1.0', '@foxglove/rosmsg@5.0.5',
            '@foxglove/rosmsg2-serialization@3.1.0']


#: Foxglove's live-view client (test_live_view.py): the readers above plus @foxglove/ws-protocol
#: over the ws package (Node 20 has no WebSocket of its own)
LIVE_PACKAGES = PACKAGES + ['@foxglove/ws-protocol@0.8.0', 'ws@8.23.0']


def cache_dir(name='foxglove-readers'):
    """The readers' directory; another package set ``name`` lives beside it."""
    readers = os.environ.get('RGPC_NODE_CACHE') or os.path.join(
        os.path.expanduser('~'), '.cache', 'rgpc_ros', 'foxglove-readers')
    return readers if name == 'foxglove-readers' else os.path.join(os.path.dirname(readers),
                                                                     name)


def node_modules(packages=PACKAGES, name='foxglove-readers'):
    """Directory holding the pinned ``packages`` (installed on first use into the cache
    directory ``name``)."""
    node, npm = shutil.which('node'), shutil.which('npm')
    if not node or not npm:
        pytest.skip('node/npm not installed: Foxglove\'s TypeScript readers cannot run '
                    '(install Node.js ≥ 18 to run this check)')
    d = cache_dir(name)
    os.makedirs(d, exist_ok=True)
    stamp = os.path.join(d, 'installed.json')
    with open(os.path.join(d, '.lock'), 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            with open(stamp) as fh:
                if json.load(fh) == packages:
                    return os.path.join(d, 'node_modules')
        except (OSError, ValueError):
            pass
        if not os.path.isfile(os.path.join(d, 'package.json')):
            with open(os.path.join(d, 'package.json'), 'w') as fh:
                json.dump({'name': 'rgpc-foxglove-readers', 'private': True}, fh)
        p = subprocess.run([npm, 'install', '--no-audit', '--no-fund', '--ignore-scripts',
                            *packages], cwd=d, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f'npm install {" ".join(packages)} failed:\n{p.stderr[-2000:]}'
        with open(stamp, 'w') as fh:
            json.dump(packages, fh)
    return os.path.join(d, 'node_modules')


def foxglove_read(path):
    """Read ``path`` with Foxglove's readers: the JSON document of foxglove_read.mjs."""
    mods = node_modules()
    p = subprocess.run(['node', os.path.join(HERE, 'foxglove_read.mjs'), str(path)],
                       capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, RGPC_NODE_MODULES=mods))
    assert p.returncode == 0, f'Foxglove\'s readers refused {path}:\n{p.stderr[-3000:]}'
    return json.loads(p.stdout)

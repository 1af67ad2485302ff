"""doc/performance.md, node start-up: a node process that runs laws, plants or recordings does
not import python-control or scipy.signal (seconds per process); the design server imports
scipy.signal (python-control only when it designs)."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(120)

HEAVY = ('control', 'scipy.signal')
LIGHT_NODES = ('controller', 'plant', 'disturbance', 'recorder', 'player', 'excitation',
               'live_view')


def _heavy_imported(module):
    code = (f'import sys, {module}; '
            f'print(" ".join(m for m in {HEAVY!r} if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True)
    return out.stdout.split()


@pytest.mark.parametrize('node', LIGHT_NODES)
def test_a_node_that_runs_laws_or_signals_imports_no_design_library(node):
    assert _heavy_imported(f'rgpc_ros.nodes.{node}') == []


def test_the_design_server_imports_scipy_signal():
    # the check can fail: the node that designs does import one of them
    assert _heavy_imported('rgpc_ros.nodes.design_server') == ['scipy.signal']

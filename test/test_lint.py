"""Lint is a test (as in every ROS example package's test_flake8): ruff with the project's
ruff.toml (pycodestyle errors and warnings, pyflakes, lines ≤ 100) over the package, the tests
and the benchmarks."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(120)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_ruff_finds_nothing():
    ruff = os.path.join(os.path.dirname(sys.executable), 'ruff')
    assert os.path.exists(ruff), 'ruff is pinned in requirements.txt: run scripts/setup'
    res = subprocess.run([ruff, 'check', '--no-cache', '--output-format', 'concise',
                          'rgpc_ros', 'test', 'bench'], cwd=ROOT, capture_output=True,
                         text=True, timeout=100)
    assert res.returncode == 0, res.stdout + res.stderr

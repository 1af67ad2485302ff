"""Shared fixtures.  DDS discovery stays on this machine for every test process, on a domain
this process has claimed for itself (rgpc_ros.domains): set here, before any test starts rclpy,
and inherited by the node processes the tests start."""

import io
import os
import warnings

import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all
from rgpc_ros.domains import claim_domain_id
from rgpc_ros.paths import config_path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())

warnings.filterwarnings('ignore', module='scipy.signal')


@pytest.fixture(scope='session')
def paper_params():
    return validate(load_yaml(config_path('paper.yaml')))


@pytest.fixture(scope='session')
def paper_design(paper_params):
    return design_all(paper_params)


@pytest.fixture(scope='session')
def paper_analysis(paper_design):
    return paper_design.analysis()


@pytest.fixture
def rgpc(capsys):
    """``rgpc(*argv)`` runs the ``rgpc`` command in this process: ``(exit code, stdout,
    stderr)``."""
    from rgpc_ros import cli

    def run(*argv):
        out = io.StringIO()
        code = cli.main(list(argv), out=out)
        return code, out.getvalue(), capsys.readouterr().err
    return run


@pytest.fixture
def loop():
    """``loop(flat, law=…, mode=…, recorder=…)`` builds a :class:`LoopRun` on a context and
    domain of its own (entered); every run built is shut down after the test, whatever
    happened."""
    from ros_helpers import loop_run
    runs = []

    def make(flat, **kwargs):
        run = loop_run(flat, **kwargs).__enter__()
        runs.append(run)
        return run
    yield make
    for run in runs:
        run.close()

"""Shared fixtures.  DDS discovery stays on this machine for every test process: the
environment is set here, before any test imports rclpy."""

import os
import warnings

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import pytest  # noqa: E402

from rgpc_ros.core.config import load_yaml, validate  # noqa: E402
from rgpc_ros.core.design import design_all  # noqa: E402
from rgpc_ros.paths import config_path  # noqa: E402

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

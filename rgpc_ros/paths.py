"""Where the package's shared files (config YAML) live, installed or in a source tree."""

import os

__all__ = ['config_dir', 'config_path']


def config_dir():
    """share/rgpc_ros/config of an installed package, else the source tree's config/."""
    here = os.path.dirname(os.path.abspath(__file__))
    src = os.path.join(os.path.dirname(here), 'config')
    if os.path.isfile(os.path.join(src, 'paper.yaml')) and \
            os.path.isfile(os.path.join(os.path.dirname(here), 'package.xml')):
        return src                       # source tree or editable install
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory('rgpc_ros'), 'config')
    except Exception:  # noqa: BLE001 - ament index absent or package not indexed
        import sys
        return os.path.join(sys.prefix, 'share', 'rgpc_ros', 'config')


def config_path(name='paper.yaml'):
    """Path of a shipped configuration file."""
    return os.path.join(config_dir(), name)

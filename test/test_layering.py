"""The layout's promise (README "Layout"): the numerical core, the recordings (io), the CLI and
the rclpy-free ROS contract (interface, validation, cdr, intake, …) import no rclpy — the
nodes are the only adapters — and the core imports neither the nodes, io nor the CLI."""

import ast
import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(120)

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / 'rgpc_ros'


def _modules(*parts):
    for part in parts:
        path = PACKAGE / part
        files = sorted(path.glob('*.py')) if path.is_dir() else [path.with_suffix('.py')]
        for f in files:
            if f.stem == '__main__':           # runs the command when imported
                continue
            rel = f.relative_to(PACKAGE.parent).with_suffix('')
            name = '.'.join(rel.parts)
            yield name[:-len('.__init__')] if name.endswith('.__init__') else name


RCLPY_FREE = [m for m in _modules('core', 'io', 'cli', '__init__', 'interface', 'validation',
                                  'cdr', 'domains', 'intake', 'rig', 'live', 'paths')]


def test_every_module_outside_the_nodes_imports_without_rclpy():
    code = ('import importlib, sys\n'
            'for m in sys.argv[1:]:\n'
            '    importlib.import_module(m)\n'
            '    if "rclpy" in sys.modules:\n'
            '        print(m); break\n')
    out = subprocess.run([sys.executable, '-c', code, *RCLPY_FREE], capture_output=True,
                         text=True, timeout=90, check=True)
    assert len(RCLPY_FREE) > 40
    assert out.stdout.strip() == '', f'{out.stdout.strip()} brings rclpy'


def _imported_packages(path):
    """The rgpc_ros subpackages a module imports (relative or absolute), at any depth."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    depth = len(path.relative_to(PACKAGE).parts) - 1          # 1 inside core/
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level > depth and node.module:
                    out.add(node.module.split('.')[0])
                elif node.level > depth:
                    out.update(a.name for a in node.names)
            elif node.module and node.module.startswith('rgpc_ros.'):
                out.add(node.module.split('.')[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split('.')[1] for a in node.names
                       if a.name.startswith('rgpc_ros.'))
    return out


@pytest.mark.parametrize('module', sorted((PACKAGE / 'core').glob('*.py')),
                         ids=lambda p: p.stem)
def test_the_core_imports_no_node_recording_or_cli_module(module):
    assert _imported_packages(module) & {'nodes', 'io', 'cli'} == set()


@pytest.mark.parametrize('module', sorted([*(PACKAGE / 'io').glob('*.py'),
                                           *(PACKAGE / 'nodes').glob('*.py'),
                                           *PACKAGE.glob('*.py')]),
                         ids=lambda p: f'{p.parent.name}.{p.stem}')
def test_nothing_but_the_cli_imports_the_cli(module):
    assert 'cli' not in _imported_packages(module)

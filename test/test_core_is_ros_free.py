"""The core never imports rclpy: checked in the source and in a fresh interpreter."""

import ast
import subprocess
import sys

from conftest import ROOT

CORE = ROOT / 'drone_density_ros' / 'core'


def test_no_rclpy_import_in_core_sources():
    offenders = []
    for path in sorted(CORE.rglob('*.py')):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f'{path.name}: {n}' for n in names if n.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]
    assert not offenders, offenders
    assert len(list(CORE.glob('*.py'))) >= 6


def test_importing_the_core_loads_no_rclpy():
    modules = sorted('.'.join(p.relative_to(CORE).with_suffix('').parts) for p in CORE.rglob('*.py')
                     if p.stem != '__init__')
    code = ('import sys\n' + ''.join(f'import drone_density_ros.core.{m}\n' for m in modules)
            + "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]\n"
            + 'print(bad); sys.exit(1 if bad else 0)\n')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr

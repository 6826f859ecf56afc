"""Every executable the README names is installed where `ros2 run` looks and answers --help."""

import os
import re
import subprocess

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from conftest import ROOT


def readme_executables():
    """Names in the README's executables table (rows like "| `bounds` | ... |")."""
    text = (ROOT / 'README.md').read_text()
    section = text.split('## Executables', 1)[1].split('\n## ', 1)[0]
    return re.findall(r'^\| `([a-z_]+)` \|', section, flags=re.M)


def test_readme_names_executables():
    names = readme_executables()
    assert 'bounds' in names


@pytest.mark.parametrize('exe', readme_executables())
def test_installed_and_answers_help(exe):
    prefix = get_package_prefix('drone_density_ros')
    path = os.path.join(prefix, 'lib', 'drone_density_ros', exe)
    assert os.access(path, os.X_OK), f'{path} is not an installed executable'
    out = subprocess.run([path, '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'usage' in out.stdout.lower() and len(out.stdout) > 200


def test_share_holds_package_xml_and_configs():
    share = get_package_share_directory('drone_density_ros')
    assert os.path.isfile(os.path.join(share, 'package.xml'))
    assert os.path.isfile(os.path.join(share, 'config', 'default.yaml'))


def test_ros2_run_resolves_through_the_ament_index():
    out = subprocess.run(['ros2', 'run', 'drone_density_ros', 'bounds', '--json', '--no-finite'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert '"packing_number_floor": 22' in out.stdout

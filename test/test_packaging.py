"""ament_python packaging: package.xml, setup.py/setup.cfg, and a real `colcon build`."""

import configparser
import json
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig

from catkin_pkg.package import parse_package
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'ground_height_corrector'
EXECUTABLES = ('ground_height_corrector_node', 'ground-height-corrector')
CONFIG_FILE = 'ground_height_corrector.yaml'
EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'geometry_msgs', 'diagnostic_msgs', 'sensor_msgs', 'python3-numpy',
    'python3-yaml',
}

# Lists what `ros2 run <package> <executable>` can start, the way ros2run.api does it:
# the package prefix from the ament index (AMENT_PREFIX_PATH), then every executable
# file below <prefix>/lib/<package>. Run in a child process with an explicit
# environment, so nothing of this process leaks into the lookup.
ROS2_RUN_LOOKUP = r"""
import json, os, sys
from ament_index_python.packages import get_package_prefix
package = sys.argv[1]
prefix = get_package_prefix(package)
base = os.path.join(prefix, 'lib', package)
executables = []
for dirpath, dirnames, filenames in os.walk(base):
    dirnames[:] = sorted(d for d in dirnames if d[0] not in '._')
    for filename in sorted(filenames):
        path = os.path.join(dirpath, filename)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            executables.append(path)
print(json.dumps({'prefix': prefix, 'executables': executables}))
"""


def _run_python(code, *args, env=None, cwd=None):
    result = subprocess.run(
        [sys.executable, '-c', code, *args], env=env, cwd=cwd, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=300)
    assert result.returncode == 0, f'exit {result.returncode}\n{result.stdout}\n{result.stderr}'
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope='module')
def setup_info():
    """Read the arguments setup.py passes to setup(), without building anything."""
    code = r"""
import json
from distutils.core import run_setup
dist = run_setup('setup.py', stop_after='init')
print(json.dumps({
    'name': dist.get_name(),
    'version': dist.get_version(),
    'packages': dist.packages,
    'data_files': [[d, list(files)] for d, files in dist.data_files],
    'entry_points': dist.entry_points,
    'install_requires': dist.install_requires,
    'extras_require': dist.extras_require,
    'zip_safe': dist.zip_safe,
}))
"""
    return _run_python(code, cwd=str(REPO_ROOT))


# ---------------------------------------------------------------------------------------
# Static checks of the package metadata.


def test_package_xml_is_valid_format_3():
    package = parse_package(str(REPO_ROOT / 'package.xml'))
    package.validate()
    assert package.package_format == 3
    assert package.name == PACKAGE_NAME
    assert package.get_build_type() == 'ament_python'
    assert [str(license_) for license_ in package.licenses] == ['Apache-2.0']
    assert package.maintainers and package.maintainers[0].email
    assert EXEC_DEPENDS <= {dep.name for dep in package.exec_depends}
    assert 'python3-pytest' in {dep.name for dep in package.test_depends}


def test_versions_agree(setup_info):
    import ground_height_corrector

    package = parse_package(str(REPO_ROOT / 'package.xml'))
    assert setup_info['name'] == PACKAGE_NAME
    assert setup_info['version'] == package.version == ground_height_corrector.__version__


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    config = configparser.ConfigParser()
    config.read(REPO_ROOT / 'setup.cfg')
    expected = '$base/lib/' + PACKAGE_NAME
    assert config.get('develop', 'script_dir') == expected
    assert config.get('install', 'install_scripts') == expected


def test_resource_marker_exists_and_is_empty():
    marker = REPO_ROOT / 'resource' / PACKAGE_NAME
    assert marker.is_file()
    assert marker.stat().st_size == 0


def test_setup_py_data_files(setup_info):
    data_files = {directory: files for directory, files in setup_info['data_files']}
    assert data_files['share/ament_index/resource_index/packages'] == [
        'resource/' + PACKAGE_NAME]
    assert data_files['share/' + PACKAGE_NAME] == ['package.xml']
    assert 'config/' + CONFIG_FILE in data_files['share/' + PACKAGE_NAME + '/config']
    for files in data_files.values():
        for name in files:
            assert (REPO_ROOT / name).is_file(), name


def test_setup_py_packages_and_entry_points(setup_info):
    assert PACKAGE_NAME in setup_info['packages']
    assert PACKAGE_NAME + '.model' in setup_info['packages']
    assert not any(p == 'test' or p.startswith('test.') for p in setup_info['packages'])
    scripts = {entry.split('=')[0].strip(): entry.split('=')[1].strip()
               for entry in setup_info['entry_points']['console_scripts']}
    assert scripts == {
        'ground_height_corrector_node': 'ground_height_corrector.node:main',
        'ground-height-corrector': 'ground_height_corrector.cli:main',
    }
    assert set(setup_info['extras_require']) >= {'validation', 'plots'}
    assert setup_info['zip_safe'] is False


def test_pins_are_exact():
    """Every requirement line pins one version with ==."""
    for name in ('requirements.txt', 'requirements-validation.txt'):
        for number, line in enumerate((REPO_ROOT / name).read_text().splitlines(), 1):
            line = line.split('#', 1)[0].strip()
            if line:
                assert line.count('==') == 1 and not any(c in line for c in '<>~!,;'), (
                    f'{name}:{number}: {line!r} is not pinned with ==')


def test_ros_traffic_is_confined_to_loopback():
    """Conftest set the ROS isolation variables before any test could import rclpy."""
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 0 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    for name in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER'):
        assert name not in os.environ, name


# ---------------------------------------------------------------------------------------
# What `pip install` and `colcon build` actually install.


@pytest.mark.slow
def test_pip_install_puts_console_scripts_in_bin(tmp_path):
    """`pip install .` ignores setup.cfg's lib/ script dirs: the scripts land in bin/."""
    source = tmp_path / 'src'
    shutil.copytree(
        REPO_ROOT, source,
        ignore=shutil.ignore_patterns(
            '.git', '.venv', 'build', 'install', 'log', 'out', '*.egg-info', '__pycache__',
            '.pytest_cache', '.hypothesis', 'test', 'bench', 'demo_output'))
    # --target, not --prefix: pip would first uninstall this environment's editable copy.
    target = tmp_path / 'target'
    result = subprocess.run(
        [sys.executable, '-m', 'pip', 'install', '--quiet', '--disable-pip-version-check',
         '--no-deps', '--no-build-isolation', '--no-index', '--no-warn-script-location',
         '--target', str(target), str(source)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, timeout=600)
    assert result.returncode == 0, result.stdout
    installed = sorted(str(path.relative_to(target)) for path in target.rglob('*'))
    for executable in EXECUTABLES:
        path = target / 'bin' / executable
        assert path.is_file() and os.access(path, os.X_OK), installed
    elsewhere = [path for path in installed
                 if path.rsplit('/', 1)[-1] in EXECUTABLES and not path.startswith('bin/')]
    assert not elsewhere, installed
    assert (target / PACKAGE_NAME / '__init__.py').is_file(), installed


def test_this_environment_has_the_console_scripts():
    """The venv `make` sets up (editable install) has both scripts in its bin/."""
    from importlib import metadata

    try:
        metadata.distribution(PACKAGE_NAME)
    except metadata.PackageNotFoundError:
        pytest.skip('ground_height_corrector is not pip-installed in this environment')
    scripts = pathlib.Path(sysconfig.get_path('scripts'))
    for executable in EXECUTABLES:
        assert (scripts / executable).is_file(), scripts / executable


def _shebang_interpreter(path):
    first = path.read_bytes().split(b'\n', 1)[0].decode()
    assert first.startswith('#!'), f'{path}: no shebang: {first!r}'
    return pathlib.Path(first[2:].strip().split()[0])


@pytest.mark.slow
def test_colcon_install_layout(colcon_install):
    prefix = colcon_install
    share = prefix / 'share' / PACKAGE_NAME
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / PACKAGE_NAME).is_file()
    assert (share / 'package.xml').read_bytes() == (REPO_ROOT / 'package.xml').read_bytes()
    for name in (CONFIG_FILE, 'multibody.yaml'):
        installed = share / 'config' / name
        assert installed.read_bytes() == (REPO_ROOT / 'config' / name).read_bytes(), name
    site_packages = list(prefix.glob('lib/python3*/site-packages'))
    assert len(site_packages) == 1, site_packages
    assert (site_packages[0] / PACKAGE_NAME / '__init__.py').is_file()
    assert (site_packages[0] / PACKAGE_NAME / 'model' / '__init__.py').is_file()
    assert not (site_packages[0] / 'test').exists()


@pytest.mark.slow
def test_ros2_run_finds_the_executables(colcon_install):
    """Resolve the executables exactly as `ros2 run` does, from AMENT_PREFIX_PATH alone."""
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = str(colcon_install)
    found = _run_python(ROS2_RUN_LOOKUP, PACKAGE_NAME, env=env)
    assert pathlib.Path(found['prefix']) == colcon_install
    lib = colcon_install / 'lib' / PACKAGE_NAME
    assert sorted(found['executables']) == sorted(str(lib / name) for name in EXECUTABLES)
    for name in EXECUTABLES:
        assert os.access(lib / name, os.X_OK)


@pytest.mark.slow
def test_installed_executables_start_this_venv_python(colcon_install):
    """Check colcon wrote the scripts for the Python that ran it: the project venv's."""
    venv_bin = pathlib.Path(sys.executable).absolute().parent
    for name in EXECUTABLES:
        interpreter = _shebang_interpreter(colcon_install / 'lib' / PACKAGE_NAME / name)
        assert interpreter.absolute().parent == venv_bin, (name, interpreter, venv_bin)
        assert os.access(interpreter, os.X_OK)


@pytest.mark.slow
def test_sourced_workspace_resolves_to_the_install(colcon_install, colcon_env):
    """After `source install/local_setup.bash` the package and its modules come from there."""
    code = r"""
import json, sys
from ament_index_python.packages import get_package_prefix, get_package_share_directory
import ground_height_corrector
print(json.dumps({
    'prefix': get_package_prefix(sys.argv[1]),
    'share': get_package_share_directory(sys.argv[1]),
    'module': ground_height_corrector.__file__,
}))
"""
    found = _run_python(code, PACKAGE_NAME, env=colcon_env, cwd=str(colcon_install))
    assert pathlib.Path(found['prefix']) == colcon_install
    assert pathlib.Path(found['share']) == colcon_install / 'share' / PACKAGE_NAME
    assert pathlib.Path(found['module']).is_relative_to(colcon_install), found['module']
    assert colcon_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'

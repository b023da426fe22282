"""The launch file: what it starts, with which arguments, installed as ROS packages do.

The static checks read ``launch/ground_height_corrector.launch.py`` with ``ast`` and
always run; launching it needs ``launch`` and ``launch_ros``, which are skipped where
they are not installed. (``import launch`` alone proves nothing: from the repository
root the ``launch/`` directory itself imports as an empty namespace package.)
"""

import ast
import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import pytest
import yaml

from ground_height_corrector.ros import launch_params

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = 'ground_height_corrector'
LAUNCH_FILE = REPO_ROOT / 'launch' / 'ground_height_corrector.launch.py'
DOC = REPO_ROOT / 'doc' / 'launch.md'
CONFIG = REPO_ROOT / 'config' / 'ground_height_corrector.yaml'
TOPIC_PARAMETERS = ('surface_topic', 'walking_topic', 'touchdown_topic', 'robot_state_topic',
                    'odometry_topic', 'imu_topic', 'output_topic')
# Topics without a remapping argument: footstep_risk, an optional output (its parameter).
NOT_REMAPPED = ('risk_topic',)


def tree():
    return ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))


def calls(name):
    """Every call of ``name`` (a plain name or an attribute) in the launch file."""
    for node in ast.walk(tree()):
        if isinstance(node, ast.Call):
            func = node.func
            called = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', None)
            if called == name:
                yield node


def module_constant(name):
    for node in tree().body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f'{name} is not a module-level constant of {LAUNCH_FILE.name}')


def keyword(call, name):
    return next((k.value for k in call.keywords if k.arg == name), None)


def declared_arguments():
    names = []
    for call in calls('DeclareLaunchArgument'):
        first = call.args[0] if call.args else keyword(call, 'name')
        assert isinstance(first, ast.Constant) and isinstance(first.value, str), (
            f'line {call.lineno}: declare launch arguments by a literal name')
        names.append(first.value)
    return names


def documented_arguments():
    """Return the first column of the argument table of doc/launch.md."""
    names = re.findall(r'^\| `([a-z_]+)` \|', DOC.read_text(), flags=re.MULTILINE)
    assert names, f'no argument table in {DOC}'
    return names


@pytest.fixture(scope='module')
def setup_info():
    """setup.py's data_files and console scripts (run_setup, nothing built)."""
    code = ("import json\nfrom distutils.core import run_setup\n"
            "dist = run_setup('setup.py', stop_after='init')\n"
            "print(json.dumps({'data_files': [[d, list(f)] for d, f in dist.data_files],"
            " 'scripts': dist.entry_points['console_scripts']}))\n")
    result = subprocess.run([sys.executable, '-c', code], cwd=str(REPO_ROOT),
                            stdin=subprocess.DEVNULL, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


# -- static: always run ----------------------------------------------------------------------
def test_starts_the_installed_executable(setup_info):
    scripts = {entry.split('=')[0].strip() for entry in setup_info['scripts']}
    nodes = list(calls('Node'))
    assert len(nodes) == 1
    assert module_constant('EXECUTABLE') in scripts
    assert module_constant('PACKAGE') == PACKAGE
    for argument in ('package', 'executable', 'name'):
        assert isinstance(keyword(nodes[0], argument), ast.Name)    # the constants above


def test_default_params_file_is_packaged_and_installed(setup_info):
    (join,) = [c for c in calls('PathJoinSubstitution')]
    parts = [p.value for p in join.args[0].elts[1:]]
    relative = '/'.join(parts)
    assert (REPO_ROOT / relative) == CONFIG and CONFIG.is_file()
    data_files = dict((d, f) for d, f in setup_info['data_files'])
    assert relative in data_files[f'share/{PACKAGE}/{parts[0]}']


def test_launch_file_is_installed(setup_info):
    data_files = dict((d, f) for d, f in setup_info['data_files'])
    assert 'launch/' + LAUNCH_FILE.name in data_files[f'share/{PACKAGE}/launch']


@pytest.mark.slow
def test_colcon_installs_the_launch_file(colcon_install):
    """Where `ros2 launch ground_height_corrector <file>` looks: share/<package>/launch."""
    installed = colcon_install / 'share' / PACKAGE / 'launch' / LAUNCH_FILE.name
    assert installed.read_bytes() == LAUNCH_FILE.read_bytes()
    assert (colcon_install / 'share' / PACKAGE / 'config' / CONFIG.name).is_file()


def test_arguments_are_the_documented_ones():
    declared = declared_arguments()
    assert len(declared) == len(set(declared))
    assert sorted(declared) == sorted(documented_arguments())
    assert {'params_file', 'autostart', 'namespace'} <= set(declared)


def test_every_topic_parameter_is_remappable():
    """Each node.*_topic of the packaged file has an argument remapping its default name."""
    node_params = yaml.safe_load(CONFIG.read_text())[PACKAGE]['ros__parameters']['node']
    assert set(TOPIC_PARAMETERS) | set(NOT_REMAPPED) == {
        name for name in node_params if name.endswith('_topic')}
    remapped = module_constant('REMAPPED')
    assert set(remapped) == set(TOPIC_PARAMETERS)
    for parameter in TOPIC_PARAMETERS:
        assert remapped[parameter] == node_params[parameter], parameter
    assert set(TOPIC_PARAMETERS) <= set(declared_arguments())
    for call in calls('DeclareLaunchArgument'):       # the default: no renaming
        name = call.args[0].value
        if name in remapped:
            assert keyword(call, 'default_value').value == remapped[name]


def test_doc_defaults_match_the_config():
    text = DOC.read_text()
    node_params = yaml.safe_load(CONFIG.read_text())[PACKAGE]['ros__parameters']['node']
    for parameter in TOPIC_PARAMETERS:
        assert f'| `{parameter}` | `{node_params[parameter]}` |' in text, parameter


# -- the params file under a namespace ---------------------------------------------------------
def test_rekeyed_params_file(tmp_path):
    document = {PACKAGE: {'ros__parameters': {'walking': {'step_length': 0.3},
                                              'node': {'autostart': True}}},
                '/**': {'ros__parameters': {'walking': {'step_length': 0.1,
                                                        'step_duration': 0.7}}},
                'other_node': {'ros__parameters': {'a': 1}}}
    out = launch_params.rekeyed(document)
    assert set(out) == {'/**', 'other_node'}
    assert out['/**']['ros__parameters'] == {
        'walking': {'step_length': 0.3, 'step_duration': 0.7}, 'node': {'autostart': True}}
    assert launch_params.rekeyed({'x': {}}) == {'x': {}}
    copy = launch_params.any_namespace(str(CONFIG), str(tmp_path))
    rewritten = yaml.safe_load(pathlib.Path(copy).read_text())
    original = yaml.safe_load(CONFIG.read_text())
    assert rewritten == {'/**': original[PACKAGE]}
    missing = str(tmp_path / 'missing.yaml')
    assert launch_params.any_namespace(missing, str(tmp_path)) == missing


@pytest.mark.ros
def test_rekeyed_file_applies_in_a_namespace(tmp_path):
    """Check with rcl: the packaged key misses a namespaced node, the rekeyed copy does not."""
    copy = launch_params.any_namespace(str(CONFIG), str(tmp_path))
    code = (
        'import sys, rclpy\nfrom rclpy.node import Node\n'
        'rclpy.init(args=["x", "--ros-args", "--params-file", sys.argv[1]])\n'
        f'n = Node("{PACKAGE}", namespace="robot")\n'
        'print("walking.step_length" in n._parameter_overrides)\n')
    found = {}
    for name, path in (('packaged', str(CONFIG)), ('rekeyed', copy)):
        result = subprocess.run([sys.executable, '-c', code, path], env=dict(os.environ),
                                stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 0, result.stderr
        found[name] = result.stdout.strip().splitlines()[-1]
    assert found == {'packaged': 'False', 'rekeyed': 'True'}


# -- launching: only with launch and launch_ros ------------------------------------------------
LAUNCH_SCRIPT = r"""
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
service = LaunchService(argv=sys.argv[2:])
arguments = [tuple(a.split(':=', 1)) for a in sys.argv[2:]]
service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]), launch_arguments=arguments)]))
sys.exit(service.run())
"""


def _importable(name):
    try:
        return importlib.util.find_spec(name) is not None
    except ImportError:
        return False


HAVE_LAUNCH = _importable('launch.actions') and _importable('launch_ros.actions')


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(not HAVE_LAUNCH, reason='launch and launch_ros are not installed (ROS 2 '
                    'from PyPI wheels has no launch); the static tests above still run')
def test_launch_starts_the_node(colcon_install, colcon_env):
    from support.process import READY_TIMEOUT, running
    installed = colcon_install / 'share' / PACKAGE / 'launch' / LAUNCH_FILE.name
    assert installed.is_file()
    cmd = [sys.executable, '-c', LAUNCH_SCRIPT, str(installed), 'namespace:=ghc_launch',
           'surface_topic:=/perception/foothold']
    with running(cmd, colcon_env) as node:
        ready = node.wait_line('ready', READY_TIMEOUT)
        assert '/perception/foothold -> /ghc_launch/corrected_surface' in ready

"""Every imported distribution is declared: in package.xml (rosdep) or as a documented pip pin.

Walks every ``.py`` of the package, the launch file, the examples and the tests with
``ast``, keeps the top-level names of absolute imports that are neither the standard
library (``sys.stdlib_module_names``), nor this package, nor a module of the tests
themselves, and checks each against what a ROS workspace resolves:

* ``package.xml`` by its rosdep key (``ROSDEP``: import name -> key; a ROS package
  is its own key): the package's code needs an ``exec_depend``, the tests an
  ``exec_depend`` or a ``test_depend``;
* otherwise a pip-only distribution (no apt package behind a rosdep key): pinned in a
  requirements*.txt file (``PIP``: import name -> pip name) and listed with that exact
  pin in doc/install.md, where a workspace user finds what to ``pip install``.
"""

import ast
import pathlib
import re
import sys

from catkin_pkg.package import parse_package
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = 'ground_height_corrector'
RUNTIME_DIRS = (PACKAGE, 'launch', 'examples')     # installed or run by users: exec_depend
TEST_DIRS = ('test',)                              # exec_depend or test_depend
INSTALL_DOC = REPO_ROOT / 'doc' / 'install.md'

# Import name -> rosdep key (rosdistro's rosdep/python.yaml). A ROS package (rclpy,
# *_msgs, launch, ...) is imported by its package name, which is its key.
ROSDEP = {
    'numpy': 'python3-numpy',
    'numba': 'python3-numba',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'mcap_ros2': 'mcap-ros2-support',        # a pip key of rosdep
    'hypothesis': 'python3-hypothesis',
    'psutil': 'python3-psutil',
    'pytest': 'python3-pytest',
    'catkin_pkg': 'python3-catkin-pkg',
}
# Import name -> pip distribution, where they differ (else: '_' -> '-').
PIP = {
    'yaml': 'pyyaml',
    'mcap_ros2': 'mcap-ros2-support',
    'catkin_pkg': 'catkin-pkg',
}


def normalise(name: str) -> str:
    """Return a pip name in its canonical form (PEP 503)."""
    return re.sub(r'[-_.]+', '-', name).lower()


def top_level_imports(source: str, filename: str = '<source>') -> set[str]:
    """Return the top-level names of the absolute imports in ``source``."""
    names = set()
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def local_modules(directory: pathlib.Path) -> set[str]:
    """Names importable from ``directory`` itself (the tests' own modules and packages)."""
    return ({p.stem for p in directory.glob('*.py')}
            | {p.name for p in directory.iterdir() if (p / '__init__.py').is_file()})


def collect(dirs) -> dict[str, set[str]]:
    """Return {third-party import name: files importing it} of every .py below ``dirs``."""
    found: dict[str, set[str]] = {}
    for top in dirs:
        root = REPO_ROOT / top
        if not root.is_dir():
            continue
        for path in sorted(root.rglob('*.py')):
            local = local_modules(path.parent) | local_modules(REPO_ROOT / 'test')
            for name in top_level_imports(path.read_text(), str(path)):
                if name in sys.stdlib_module_names or name == PACKAGE or name in local:
                    continue
                found.setdefault(name, set()).add(str(path.relative_to(REPO_ROOT)))
    return found


def pinned() -> dict[str, str]:
    """Return {normalised pip name: version} of every requirements*.txt pin."""
    pins = {}
    for path in sorted(REPO_ROOT.glob('requirements*.txt')):
        for line in path.read_text().splitlines():
            line = line.split('#', 1)[0].strip()
            if '==' in line:
                name, version = line.split('==', 1)
                pins[normalise(name.split('[', 1)[0])] = version.strip()
    return pins


def declared(kind: str) -> set[str]:
    package = parse_package(str(REPO_ROOT / 'package.xml'))
    if kind == 'exec':
        return {d.name for d in package.exec_depends}
    return {d.name for d in package.exec_depends + package.test_depends}


def undeclared(imports: dict, rosdep_keys: set[str], pins: dict[str, str], doc: str) -> dict:
    """Return {import name: why} for the imports that nothing declares."""
    problems = {}
    for name, files in sorted(imports.items()):
        key = ROSDEP.get(name, name)
        if key in rosdep_keys:
            continue
        pip = normalise(PIP.get(name, name))
        if pip not in pins:
            problems[name] = (f'imported by {sorted(files)}: neither rosdep key {key!r} in '
                              f'package.xml nor pip {pip!r} pinned in requirements*.txt')
        elif not re.search(rf'`{re.escape(pip)}=={re.escape(pins[pip])}`', doc, re.I):
            problems[name] = (f'imported by {sorted(files)}: pip-only {pip}=={pins[pip]} '
                              f'is not listed with that pin in doc/install.md')
    return problems


# -- the repository ------------------------------------------------------------------------
def test_runtime_imports_are_exec_depends_or_documented_pip_pins():
    problems = undeclared(collect(RUNTIME_DIRS), declared('exec'), pinned(),
                          INSTALL_DOC.read_text())
    assert not problems, '\n'.join(f'{k}: {v}' for k, v in problems.items())


def test_test_imports_are_declared():
    problems = undeclared(collect(TEST_DIRS), declared('test'), pinned(),
                          INSTALL_DOC.read_text())
    assert not problems, '\n'.join(f'{k}: {v}' for k, v in problems.items())


def test_the_walk_sees_the_imports():
    """The collection is not vacuous: it finds what the package is known to import."""
    runtime, tests = collect(RUNTIME_DIRS), collect(TEST_DIRS)
    assert {'rclpy', 'numpy', 'numba', 'yaml', 'scipy', 'mcap', 'visualization_msgs',
            'launch', 'launch_ros'} <= set(runtime)
    assert {'pytest', 'hypothesis', 'psutil', 'catkin_pkg'} <= set(tests)
    assert 'support' not in tests and PACKAGE not in runtime and 'os' not in runtime


def test_python_rosdep_keys_are_the_known_ones():
    """A python3-* dependency in package.xml is one of the keys checked in rosdistro."""
    package = parse_package(str(REPO_ROOT / 'package.xml'))
    python_keys = {d.name for d in package.exec_depends + package.test_depends
                   if d.name.startswith('python3-') or '-' in d.name}
    known = set(ROSDEP.values()) | {'python3-pytest-timeout', 'python3-flake8-docstrings'}
    assert python_keys <= known, python_keys - known


def test_install_doc_pins_match_requirements():
    pins = pinned()
    listed = re.findall(r'`([A-Za-z0-9_.\-]+)==([^`]+)`', INSTALL_DOC.read_text())
    assert listed
    for name, version in listed:
        assert pins.get(normalise(name)) == version, f'{name}=={version} in doc/install.md'


# -- a new undeclared import fails ---------------------------------------------------------
SYNTHETIC = '''
import numpy as np
import brand_new_dist.sub
from another_new_dist import thing
from . import sibling
from os import path
import json, rclpy.node
'''


def test_a_new_import_is_caught():
    names = {n for n in top_level_imports(SYNTHETIC) if n not in sys.stdlib_module_names}
    assert names == {'numpy', 'brand_new_dist', 'another_new_dist', 'rclpy'}
    imports = {name: {'synthetic.py'} for name in names}
    problems = undeclared(imports, declared('exec'), pinned(), INSTALL_DOC.read_text())
    assert set(problems) == {'brand_new_dist', 'another_new_dist'}


@pytest.mark.parametrize('name, remove', [('numpy', 'python3-numpy'), ('rclpy', 'rclpy'),
                                          ('yaml', 'python3-yaml')])
def test_a_dropped_declaration_is_caught(name, remove):
    """Declared through package.xml only: without the key, the import is reported."""
    keys = declared('exec') - {remove}
    pins = {k: v for k, v in pinned().items() if k != normalise(PIP.get(name, name))}
    assert name in undeclared({name: {'x.py'}}, keys, pins, INSTALL_DOC.read_text())


def test_a_pip_pin_missing_from_the_install_doc_is_caught():
    problems = undeclared({'mcap': {'x.py'}}, set(), {'mcap': '1.6.0'}, 'no table here')
    assert 'doc/install.md' in problems['mcap']
    assert not undeclared({'mcap': {'x.py'}}, set(), {'mcap': '1.6.0'}, '| `mcap==1.6.0` |')

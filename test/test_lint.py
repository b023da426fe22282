"""Code style as ament_flake8 and ament_pep257 check it, configured in setup.cfg."""

import pathlib
import subprocess
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
LINT_PATHS = ['ground_height_corrector', 'test', 'doc', 'setup.py', 'launch', 'examples']


def _flake8(*args):
    cmd = [sys.executable, '-m', 'flake8', '--config', str(REPO_ROOT / 'setup.cfg'), *args]
    return subprocess.run(
        cmd, cwd=str(REPO_ROOT), stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)


def _report(result, what):
    lines = result.stdout.rstrip().splitlines()
    # With show-source each finding is three lines: location, source line, caret.
    count = sum(1 for line in lines if line and not line.startswith((' ', '\t', '^')))
    return f'{what}: {count} finding(s)\n' + '\n'.join(lines)


def test_flake8_plugins_loaded():
    """Docstring checks run only if flake8-docstrings is installed; make sure it is."""
    result = _flake8('--version')
    assert result.returncode == 0, result.stdout
    assert 'flake8-docstrings' in result.stdout, result.stdout


@pytest.mark.linter
def test_flake8():
    """Pycodestyle and pyflakes errors (ament_flake8): line length 99, ROS 2 style."""
    result = _flake8('--extend-ignore=D', *LINT_PATHS)
    if result.returncode != 0:
        pytest.fail(_report(result, 'flake8'), pytrace=False)


@pytest.mark.linter
def test_pep257():
    """Docstring conventions (ament_pep257): pep257 without the missing-docstring codes."""
    result = _flake8('--select=D', *LINT_PATHS)
    if result.returncode != 0:
        pytest.fail(_report(result, 'pep257'), pytrace=False)

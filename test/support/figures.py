"""The figures table of the reliability suite, printed at the end of the run (and saved).

Each scenario records what it measured (``FIGURES.record``); a scenario that fails
is recorded as FAILED with the error (``FIGURES.scenario``), so the table and the
saved report say which scenario failed and with what.
"""

import collections
import json
import os
import pathlib
import subprocess
import threading
import time

import pytest

from support import domain

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent


class Figures:
    """Numbers the scenarios measured, printed as a table at the end of the run."""

    def __init__(self):
        self.rows = collections.OrderedDict()     # scenario -> (held, figures text)
        self.lock = threading.Lock()

    def record(self, scenario, held, **numbers):
        """Record one scenario's result and figures (a later record replaces it)."""
        text = ', '.join(f'{k.replace("_", " ")} {_fmt(v)}' for k, v in numbers.items())
        with self.lock:
            self.rows[scenario] = (held, text, numbers)

    def markdown(self):
        lines = ['| scenario | result | figures |', '|---|---|---|']
        with self.lock:
            for scenario, (held, text, _) in self.rows.items():
                lines.append(f'| {scenario} | {"held" if held else "FAILED"} | {text} |')
        return '\n'.join(lines) + '\n'

    def as_json(self):
        with self.lock:
            return {k: {'held': held, **numbers} for k, (held, _, numbers) in self.rows.items()}


def _fmt(value):
    if isinstance(value, float):
        return f'{value:.3g}' if abs(value) < 1e4 else f'{value:.0f}'
    return str(value)


FIGURES = Figures()
REPORT_ENV = 'GHC_STRESS_REPORT'


def failure_text(excinfo, limit=400):
    """Put the exception of a failed scenario in one line: type, message, notes (a seed)."""
    exc = excinfo.value
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    notes = [str(n) for n in getattr(exc, '__notes__', ())]
    text = f'{type(exc).__name__}: {lines[0] if lines else ""}'
    if len(text) > limit:
        text = text[:limit] + ' ...'
    return ' '.join([text] + notes).replace('|', '/')


class FiguresPlugin:
    """Pytest plugin: failed scenarios into the figures; the table at the end (and saved).

    A reliability test that fails (in set-up, call or teardown) is recorded as a
    FAILED row named by the test, with its error, so a failing run says which
    scenario failed and with what.
    """

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        report = outcome.get_result()
        if (report.failed and call.excinfo is not None
                and item.path.name.startswith('test_reliability')):
            FIGURES.record(f'{item.name} ({report.when})', False,
                           error=failure_text(call.excinfo))

    def pytest_terminal_summary(self, terminalreporter):
        if not FIGURES.rows:
            return
        terminalreporter.section('reliability figures')
        for line in FIGURES.markdown().splitlines():
            terminalreporter.write_line(line)
        path = os.environ.get(REPORT_ENV)
        if path:
            write_report(pathlib.Path(path), terminalreporter.config)
            terminalreporter.write_line(f'(saved to {path})')


def _revision():
    """Short commit of the source tree, marked if files differ from it (or '?')."""
    def git(*args):
        return subprocess.run(['git', *args], cwd=REPO_ROOT, capture_output=True, text=True,
                              timeout=30).stdout.strip()
    try:
        commit = git('rev-parse', '--short', 'HEAD')
        dirty = git('status', '--porcelain', '--untracked-files=no', '--',
                    'ground_height_corrector')
    except (OSError, subprocess.SubprocessError):
        return '?'
    return f'{commit} (package sources modified in the working tree)' if dirty else commit


def write_report(path, config):
    """Write the table, the command that produced it and the raw numbers to ``path``."""
    args = ' '.join(config.invocation_params.args)
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg()) if hasattr(os, 'getloadavg') else '?'
    text = ['# Reliability figures', '',
            'Measured by the reliability suite (`test/test_reliability.py`,',
            '`test/test_reliability_inputs.py`) with', '',
            '```', f'{REPORT_ENV}={path} make stress', '```', '',
            f'(`make stress` runs `python -m pytest {args}`; `{REPORT_ENV}` names this file;',
            f'ROS_DOMAIN_ID {domain.describe()}, discovery '
            f'{os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")})',
            f'on {os.cpu_count()} cores shared with other processes (load average at the end '
            f'{load}), {time.strftime("%Y-%m-%d")}, code revision {_revision()}. `make test` '
            'runs the short profile of each scenario.', '',
            FIGURES.markdown(), '',
            '<details><summary>raw numbers (JSON)</summary>', '', '```json',
            json.dumps(FIGURES.as_json(), indent=1, sort_keys=True), '```', '</details>', '']
    path.write_text('\n'.join(text))


def register_figures(config):
    """Register :class:`FiguresPlugin` once per pytest run."""
    if not config.pluginmanager.has_plugin('ghc-reliability-figures'):
        config.pluginmanager.register(FiguresPlugin(), 'ghc-reliability-figures')

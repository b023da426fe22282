"""numba's on-disk kernel cache as the node sees it: where it is, and surviving a broken one.

numba loads the compiled kernels from, and saves them to, a cache directory: the
one in ``NUMBA_CACHE_DIR`` if that can be created and written, else
``__pycache__`` next to the sources, else a per-user directory. Two things can
go wrong at a node's start-up:

- ``NUMBA_CACHE_DIR`` is set but cannot be used (read-only, not a directory):
  numba then caches elsewhere without a word; :func:`location_problems` says so.
- A cache file is corrupt (truncated, overwritten, garbage): numba raises from
  the first call of the kernel (e.g. ``UnpicklingError``), which would fail the
  warm-up. :func:`guard` wraps the cache of every kernel of the package so that
  a failed load or save is recorded instead, and the kernel is compiled in
  memory; :data:`FAILURES` lists what failed, for one warning.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import threading

PACKAGE = 'ground_height_corrector'


@dataclasses.dataclass(frozen=True)
class Failure:
    """One failed cache access of one kernel."""

    kernel: str
    action: str            # 'load' or 'save'
    path: str              # the cache directory
    error: str


class Failures:
    """Thread-safe list of cache failures, in order."""

    def __init__(self):
        self._lock = threading.Lock()
        self._items: list[Failure] = []

    def add(self, failure: Failure) -> None:
        """Record one failure."""
        with self._lock:
            self._items.append(failure)

    def since(self, index: int) -> list[Failure]:
        """Failures recorded after the first ``index`` ones."""
        with self._lock:
            return list(self._items[index:])

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


FAILURES = Failures()


class TolerantCache:
    """A numba function cache whose load and save failures compile in memory instead."""

    def __init__(self, inner, kernel: str, failures: Failures = FAILURES):
        self._inner = inner
        self._kernel = kernel
        self._failures = failures

    def _record(self, action: str, exc: Exception) -> None:
        self._failures.add(Failure(self._kernel, action, str(self._inner.cache_path),
                                   f'{type(exc).__name__}: {exc}'))

    def load_overload(self, sig, target_context):
        """Load a compiled overload; None (compile it) if the cache cannot be read."""
        try:
            return self._inner.load_overload(sig, target_context)
        except Exception as exc:  # noqa: BLE001 - any broken file: compile instead
            self._record('load', exc)
            return None

    def save_overload(self, sig, data):
        """Save a compiled overload if the cache can be written; the kernel works either way."""
        try:
            self._inner.save_overload(sig, data)
        except Exception as exc:  # noqa: BLE001 - read-only or broken index
            self._record('save', exc)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def package_dispatchers(prefix: str = PACKAGE) -> list:
    """Return every numba dispatcher defined by an imported module of the package."""
    from numba.core.dispatcher import Dispatcher
    seen: dict[int, object] = {}
    for name, module in list(sys.modules.items()):
        if module is None or not (name == prefix or name.startswith(prefix + '.')):
            continue
        for value in list(vars(module).values()):
            if isinstance(value, Dispatcher) and value.__module__.startswith(prefix):
                seen.setdefault(id(value), value)
    return list(seen.values())


def guard(dispatchers) -> int:
    """Wrap the on-disk cache of each dispatcher in a :class:`TolerantCache`.

    Idempotent. Returns how many dispatchers have an on-disk cache.
    """
    cached = 0
    for dispatcher in dispatchers:
        cache = getattr(dispatcher, '_cache', None)
        if cache is None or getattr(cache, 'cache_path', None) is None:
            continue                    # no on-disk cache (NullCache): nothing to guard
        cached += 1
        if not isinstance(cache, TolerantCache):
            dispatcher._cache = TolerantCache(cache, dispatcher.py_func.__qualname__)
    return cached


def cache_paths(dispatchers) -> list[str]:
    """Distinct cache directories the dispatchers use (none: in memory only)."""
    paths = {getattr(getattr(d, '_cache', None), 'cache_path', None) for d in dispatchers}
    return sorted(str(p) for p in paths if p)


def _writable(path: str) -> str | None:
    """None if ``path`` is (or can be made) a writable directory, else why not."""
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def location_problems(dispatchers, configured: str | None = None) -> list[str]:
    """One line per problem with where numba caches the kernels (empty: none)."""
    if configured is None:
        import numba
        configured = numba.config.CACHE_DIR
    paths = cache_paths(dispatchers)
    where = ', '.join(paths) if paths else 'nowhere (compiled in memory at every start)'
    problems = []
    if configured:
        reason = _writable(configured)
        if reason is not None:
            problems.append(f'numba cache: NUMBA_CACHE_DIR={configured} cannot be used '
                            f'({reason}); numba caches the kernels in {where} instead')
    for path in paths:
        reason = _writable(path)
        if reason is not None:
            problems.append(f'numba cache: {path} is not writable ({reason}); kernels '
                            'missing from it are compiled in memory at every start')
    return problems


def describe(failures: list[Failure]) -> str:
    """One warning line for the failures of a warm-up."""
    kernels = sorted({f.kernel for f in failures})
    paths = sorted({f.path for f in failures})
    first = failures[0]
    return (f'numba cache: {len(failures)} failed access(es) for {len(kernels)} kernel(s) '
            f'({", ".join(kernels[:6])}{", ..." if len(kernels) > 6 else ""}; first: '
            f'{first.action} {first.error}); compiled them in memory. Remove the broken '
            f'cache files in {", ".join(paths)} to let numba rebuild them')

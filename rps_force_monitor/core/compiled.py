"""
Compiled kernels: one source, run by Numba in nopython mode or as plain Python.

The per-sample arithmetic (forward kinematics, loads, motion and inertia, the
decoupled solve) is written once over floats, tuples and small arrays, and the
decorators here compile it. With ``NUMBA_DISABLE_JIT=1`` the same functions run as
plain Python (the test suite runs the core tests both ways).

Compiled code is cached on disk, so that only the first start after an install pays
for compilation. Numba invalidates a cached function when its own file changes but
not when a kernel it calls from another file does; so every kernel of the package is
cached in a folder named after a hash of the core's sources, of the kernel files
outside it that other files' kernels call, and of the versions of Python and Numba:
any change to any of them compiles afresh. The folder is
``$RPS_FORCE_MONITOR_CACHE`` when set, else ``rps_force_monitor`` in the user's cache
folder (``$XDG_CACHE_HOME`` or ``~/.cache``). Where it cannot be written (a read-only
home, say), the kernels are compiled in memory at every start, and a warning says so
once.

Inside the folder a kernel's files lie under its module's place in the package
(``core/``, ``monitoring/``), not under a hash of the folder the package is installed
in, as Numba's own locator puts them: so installs of the same sources (a colcon
workspace, a pip environment, a second checkout) share the compiled kernels, and the
first start after an install elsewhere is a warm start. Numba checks each file's
contents (a SHA-256 of its source) before it uses what is cached for it.
"""

from __future__ import annotations

from collections.abc import Callable
import hashlib
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, TypeVar
import warnings

import numba
from numba.core import caching as numba_caching, event as numba_event
import numpy as np

__all__ = ['CACHE_ENVIRONMENT', 'JIT_ENABLED', 'CacheWarning', 'as_bool', 'as_int64',
           'cache_directory', 'kernel', 'on_first_compile', 'parallel_kernel', 'parallel_range']

F = TypeVar('F', bound=Callable[..., Any])

CACHE_ENVIRONMENT = 'RPS_FORCE_MONITOR_CACHE'
JIT_ENABLED = not numba.config.DISABLE_JIT  # type: ignore[attr-defined]
# Iterations a parallel kernel spreads over its threads (plain range when interpreted).
parallel_range = numba.prange
# Numba types an int or bool constant that one kernel passes another as a literal of its
# own, Literal[int](1), and compiles the callee and its whole tree once more for it,
# beside the int64 every other caller passes: seconds of a cold start each. A kernel
# passes as_int64(CONSTANT) or as_bool(False) instead, typed as a variable's.
as_int64: Callable[[int], int] = np.int64  # type: ignore[assignment]
as_bool: Callable[[bool], bool] = np.bool_  # type: ignore[assignment]


class CacheWarning(UserWarning):
    """The compiled kernels cannot be cached on disk: every start compiles them again."""


# Kernel files outside the core that a kernel in another file calls (the live cycle
# calls the input step's; the node's cycle the live cycle's, the wire's fill and the
# diagnostics' peaks): their sources join the core's in the cache folder's hash.
_CALLED = ('monitoring/inputs.py', 'monitoring/live.py', 'monitoring/wire.py',
           'monitoring/diagnostics.py')


def _source_key() -> str:
    """Hash the core's sources and the versions that decide what Numba compiles."""
    digest = hashlib.sha256(f'{sys.version} numba {numba.__version__}'.encode())
    package = Path(__file__).parent.parent
    for path in [*sorted(package.glob('core/*.py')), *(package / name for name in _CALLED)]:
        digest.update(path.name.encode() + b'\0' + path.read_bytes())
    return digest.hexdigest()[:16]


def _find_cache_directory() -> tuple[Path | None, str]:
    root = os.environ.get(CACHE_ENVIRONMENT)
    if root:
        base = Path(root)
    else:
        base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / (
            'rps_force_monitor')
    path = base / _source_key()
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()  # writable, not only present
    except OSError as err:
        return None, f'{path}: {err.strerror or err}'
    return path, ''


_CACHE, _CACHE_PROBLEM = _find_cache_directory() if JIT_ENABLED else (None, '')
if JIT_ENABLED and _CACHE is None:
    warnings.warn(
        f'rps_force_monitor cannot cache its compiled kernels ({_CACHE_PROBLEM}): they are '
        f'compiled at every start instead, which takes seconds; set {CACHE_ENVIRONMENT} to a '
        'writable folder to keep them', CacheWarning, stacklevel=2)


_PACKAGE = Path(__file__).resolve().parent.parent


class _PackageCacheLocator(numba_caching._SourceFileBackedLocatorMixin,  # type: ignore[misc]
                           numba_caching._CacheLocator):
    """Numba's locator for this package's kernels: by their place in it, not on disk."""

    def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        place = Path(py_file).resolve().parent.relative_to(_PACKAGE)
        assert _CACHE is not None, 'from_function makes none without a cache'
        self._cache_path = str(_CACHE / '_'.join(place.parts or ('package',)))

    def get_cache_path(self) -> str:
        return self._cache_path

    @classmethod
    def from_function(cls, py_func: Callable[..., Any],
                      py_file: str) -> _PackageCacheLocator | None:
        if _CACHE is None or _PACKAGE not in Path(py_file).resolve().parents:
            return None  # another package's kernel: Numba's own locators
        return super().from_function(  # type: ignore[no-any-return,no-untyped-call]
            py_func, py_file)


if _CACHE is not None:  # before every other locator, which keep every other package's
    numba_caching.CacheImpl._locator_classes.insert(0, _PackageCacheLocator)


def cache_directory() -> Path | None:
    """Return the folder the compiled kernels are cached in, or None when there is none."""
    return _CACHE


class _FirstCompile(numba_event.Listener):  # type: ignore[misc]
    """Numba's compile events: ``say`` at the first one of a kernel cached on disk."""

    def __init__(self, say: Callable[[], None]) -> None:
        self._say: Callable[[], None] | None = say

    def on_start(self, event: Any) -> None:
        cache = getattr((event.data or {}).get('dispatcher'), '_cache', None)
        if self._say is not None and cache is not None and not isinstance(
                cache, numba_caching.NullCache):
            say, self._say = self._say, None
            say()

    def on_end(self, event: Any) -> None:
        pass


def on_first_compile(say: Callable[[], None]) -> None:
    """
    Call ``say`` once, when a kernel cached on disk is first compiled in this process.

    Numba compiles a cached kernel only when its cache has nothing for it (an empty
    folder, a changed source, another processor): this says so whatever the reason,
    as the compilation starts.
    """
    numba_event.register('numba:compile', _FirstCompile(say))  # type: ignore[no-untyped-call]


def _compile(function: F, **options: Any) -> F:
    if not JIT_ENABLED:
        return function
    # error_model 'numpy': a division by zero gives inf or NaN, as NumPy's, without a check
    # on every division; the kernels test what they divide by where it matters.
    options.update(nogil=True, error_model='numpy')
    if _CACHE is None:
        return numba.njit(**options)(function)  # type: ignore[no-any-return]
    return numba.njit(cache=True, **options)(function)  # type: ignore[no-any-return]


def kernel(function: F) -> F:
    """Compile a per-sample function (or return it as it is when the JIT is disabled)."""
    return _compile(function)


def parallel_kernel(function: F) -> F:
    """Compile a function whose :data:`parallel_range` loops run over all the cores."""
    return _compile(function, parallel=True)

"""One numba cache for every copy of fo-ros on a machine.

numba's default cache (``cache=True``) lives in ``__pycache__`` beside each source file, so every
install path compiles the same kernels again: a fresh clone, the colcon install in ``ros_ws/``,
a pip install into another venv, each paid the ~1 min engine compile and the nodes' kernels.
The index of numba's cache is keyed by the source file's *content* hash (numba >= 0.61) and the
function's bytecode, never by its path, so compiled code can be shared across paths; only the
folder numba picks is path-dependent.

:class:`SharedCacheLocator` puts the cache of fo-ros's own modules in
``<root>/<generation>/<package>_<module>-<hash>/`` with

* ``<root>``: ``$FO_NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/fo-ros/numba``, else
  ``~/.cache/fo-ros/numba``;
* ``<generation>``: numba's version and the Python version (and each of :data:`FORM_VARS` that is set);
* ``<package>_<module>-<hash>``: one folder per module *and content* (the first 16 hex digits
  of the source's sha256), so two checkouts whose sources differ never overwrite each other's
  entries, while identical sources in any install path share one.

Kernels inlined from another module are not part of a module's key (as with numba's own cache):
a kernel that calls another module's kernels guards itself with
:func:`flush_if_inlined_changed` (the engine, the switch replay).

Any other library's functions, and fo-ros when ``NUMBA_CACHE_DIR`` is set (the user's choice
wins) or when the folder cannot be written, keep numba's own locators. :func:`install` is called
by each package's ``__init__`` before any kernel module is imported; it is idempotent.
Old generations are never read again; ``rm -rf ~/.cache/fo-ros`` reclaims them.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
from pathlib import Path

PACKAGES = ('fo_robot_sim', 'fo_controllers', 'fo_tuner')
_GEN = None
#: The environment variables that force a kernel's compile-time form, and their generation
#: tags (:func:`forced_form`, :func:`generation`).
FORM_VARS = {'FO_FAST_IR': 'fastir', 'FO_PLANT_HALVES': 'halves'}


def forced_form(var: str, default) -> bool:
    """A kernel form's compile-time switch: ``$var`` when set (``1`` / ``0``), else
    ``default()`` (the target's best form). ``var`` must be one of :data:`FORM_VARS`, so that a
    forced form always compiles into a cache generation of its own."""
    if var not in FORM_VARS:
        raise KeyError(f'{var} is not in numba_cache.FORM_VARS')
    value = os.environ.get(var)
    return value == '1' if value else bool(default())


def cache_root() -> Path:
    env = os.environ.get('FO_NUMBA_CACHE_DIR')
    if env:
        return Path(env)
    xdg = os.environ.get('XDG_CACHE_HOME')
    return (Path(xdg) if xdg else Path.home() / '.cache') / 'fo-ros' / 'numba'


@functools.lru_cache(maxsize=None)
def _package_dirs() -> dict:
    out = {}
    for pkg in PACKAGES:
        try:
            spec = importlib.util.find_spec(pkg)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.submodule_search_locations:
            out[pkg] = Path(list(spec.submodule_search_locations)[0]).resolve()
    return out


def generation() -> str:
    """numba's and Python's version: compiled code is never shared across either. A forced
    form of a kernel (:data:`FORM_VARS`: ``FO_FAST_IR`` for :data:`fo_controllers.laws.FAST_IR`,
    ``FO_PLANT_HALVES`` for :data:`fo_robot_sim.plant.HALVES`; compile-time constants numba's
    cache does not key on) gets a generation of its own."""
    global _GEN
    if _GEN is None:
        import numba
        _GEN = f'numba{numba.__version__}-py{sys.version_info[0]}{sys.version_info[1]}'
        for var, tag in FORM_VARS.items():
            if os.environ.get(var):
                _GEN += f'-{tag}{os.environ[var]}'
    return _GEN


def module_folder(py_file) -> str:
    """``<package>_<module path>-<content hash>`` of one of our source files."""
    pkg, rel = _owner(py_file)
    digest = hashlib.sha256(Path(py_file).read_bytes()).hexdigest()[:16]
    return '_'.join((pkg,) + rel.with_suffix('').parts) + '-' + digest


def _owner(py_file: str):
    """(package, path relative to it) when ``py_file`` belongs to one of our packages."""
    p = Path(py_file).resolve()
    for pkg, d in _package_dirs().items():
        try:
            return pkg, p.relative_to(d)
        except ValueError:
            continue
    return None


def _make_locator():
    from numba.core.caching import _CacheLocator, _SourceFileBackedLocatorMixin

    class SharedCacheLocator(_SourceFileBackedLocatorMixin, _CacheLocator):
        """numba cache locator: fo-ros's modules -> one shared folder per source generation."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(cache_root() / generation() / module_folder(py_file))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            from numba.core import config
            if config.CACHE_DIR or not os.path.exists(py_file) or _owner(py_file) is None:
                return None
            return super().from_function(py_func, py_file)   # None when not writable

    return SharedCacheLocator


def install() -> None:
    """Put :class:`SharedCacheLocator` first in numba's locator list (once per process)."""
    try:
        from numba.core.caching import CacheImpl
    except Exception:            # numba internals moved: keep numba's own locators
        return
    if any(getattr(c, '__name__', '') == 'SharedCacheLocator' for c in CacheImpl._locator_classes):
        return
    CacheImpl._locator_classes = [_make_locator()] + list(CacheImpl._locator_classes)


def flush_if_inlined_changed(dispatchers, modules, name: str) -> None:
    """Drop the on-disk caches of ``dispatchers`` when the sources of ``modules`` (the kernels
    they inline from other files) or numba's version differ from the stamp ``<name>.deps``
    stored beside them: numba's cache checks only a function's own file. Never raises (a cache
    that cannot be read or written compiles as usual)."""
    try:
        import numba
        h = hashlib.sha256()
        for mod in modules:
            try:
                h.update(Path(mod.__file__).read_bytes())
            except OSError:
                h.update(repr(mod).encode())
        h.update(numba.__version__.encode())
        stamp = h.hexdigest()
        caches = [d._cache for d in dispatchers]
        stamp_file = os.path.join(caches[0]._cache_path, name + '.deps')
        old = None
        if os.path.exists(stamp_file):
            with open(stamp_file) as f:
                old = f.read().strip()
        if old != stamp:
            for c in caches:
                c.flush()
            tmp = f'{stamp_file}.{os.getpid()}.tmp'
            with open(tmp, 'w') as f:
                f.write(stamp)
            os.replace(tmp, stamp_file)
    except Exception:
        pass


def cache_dir_of(dispatcher) -> str | None:
    """The folder a compiled function's cache lives in (None if it is not cached)."""
    cache = getattr(dispatcher, '_cache', None)
    return getattr(cache, '_cache_path', None)

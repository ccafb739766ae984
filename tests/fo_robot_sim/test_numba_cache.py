"""fo_robot_sim.numba_cache: one numba cache for every install path of the same sources."""
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import fo_robot_sim
from fo_robot_sim import numba_cache as nc

PKG = Path(fo_robot_sim.__file__).resolve().parent

KERNEL = "import numba\n\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"
PROBE = textwrap.dedent("""
    import json
    import fo_robot_sim
    from fo_robot_sim import _probe_kernel as k
    from fo_robot_sim.numba_cache import cache_dir_of
    assert k.twice(1.5) == 3.0
    st = k.twice.stats
    print(json.dumps({'pkg': fo_robot_sim.__file__, 'dir': cache_dir_of(k.twice),
                      'hits': sum(st.cache_hits.values()), 'misses': sum(st.cache_misses.values())}))
""")


def _copy(where, extra=''):
    """A copy of the package in another folder, as a pip or colcon install places it, with a
    small cached kernel added (cheap to compile)."""
    shutil.copytree(PKG, where / 'fo_robot_sim', ignore=shutil.ignore_patterns('__pycache__'))
    (where / 'fo_robot_sim' / '_probe_kernel.py').write_text(KERNEL + extra)
    return where


def _probe(env_extra, path):
    env = {k: v for k, v in os.environ.items() if k not in ('NUMBA_CACHE_DIR',)}
    env.update(env_extra)
    env['PYTHONPATH'] = str(path)
    r = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, timeout=300,
                       env=env, cwd=path)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_our_kernels_use_the_shared_locator():
    from fo_robot_sim.plant import plant_step
    d = Path(nc.cache_dir_of(plant_step))
    assert d.parent == nc.cache_root() / nc.generation()
    assert d.name == nc.module_folder(PKG / 'plant.py')
    assert d.name.startswith('fo_robot_sim_plant-') and len(d.name.split('-')[-1]) == 16


def test_other_code_keeps_numbas_own_locator(tmp_path):
    mod = tmp_path / 'other_mod.py'
    mod.write_text('import numba\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n')
    r = subprocess.run([sys.executable, '-c', 'import other_mod, fo_robot_sim; '
                        'from fo_robot_sim.numba_cache import cache_dir_of; '
                        'print(other_mod.f(1)); print(cache_dir_of(other_mod.f))'],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={**os.environ, 'PYTHONPATH': str(tmp_path)})
    assert r.returncode == 0, r.stderr
    out = r.stdout.split()
    assert out[0] == '2'
    assert Path(out[1]) == tmp_path / '__pycache__'      # numba's in-tree default


def test_a_copy_elsewhere_loads_instead_of_compiling(tmp_path):
    """Compile once from one copy of the package into an empty shared cache, then import the same
    sources from another folder: the kernel loads from the cache instead of compiling."""
    cache = {'FO_NUMBA_CACHE_DIR': str(tmp_path / 'cache')}
    first = _probe(cache, _copy(tmp_path / 'a'))
    assert first['pkg'].startswith(str(tmp_path / 'a'))
    assert first['misses'] >= 1 and first['hits'] == 0
    assert Path(first['dir']).is_relative_to(tmp_path / 'cache')
    second = _probe(cache, _copy(tmp_path / 'b'))
    assert second['pkg'].startswith(str(tmp_path / 'b'))       # really the other copy
    assert second['dir'] == first['dir']
    assert second['hits'] >= 1 and second['misses'] == 0
    # edited sources get a folder of their own (never overwrite the other's entries)
    third = _probe(cache, _copy(tmp_path / 'c', extra='# edited\n'))
    assert third['dir'] != first['dir'] and third['misses'] >= 1 and third['hits'] == 0


def test_numba_cache_dir_wins(tmp_path):
    got = _probe({'NUMBA_CACHE_DIR': str(tmp_path / 'nb')}, _copy(tmp_path / 'a'))
    assert Path(got['dir']).is_relative_to(tmp_path / 'nb')


GUARDED = textwrap.dedent("""
    import json
    import numba
    from fo_robot_sim import _probe_inner as inner
    from fo_robot_sim.numba_cache import flush_if_inlined_changed

    @numba.njit(cache=True)
    def outer(x):
        return inner.scale(x) + 1.0

    flush_if_inlined_changed((outer,), (inner,), 'probe_outer')
    v = outer(2.0)
    st = outer.stats
    print(json.dumps({'v': v, 'hits': sum(st.cache_hits.values()), 'misses': sum(st.cache_misses.values())}))
""")


def test_inlined_kernel_change_flushes_the_callers_cache(tmp_path):
    """A cached kernel that inlines another module's kernel: numba keys its cache on its own
    file only, so after an edit of the other module it would load stale code;
    flush_if_inlined_changed drops it (the engine and the switch replay rely on this)."""
    where = _copy(tmp_path / 'a')
    pkg = where / 'fo_robot_sim'
    (pkg / '_probe_outer.py').write_text(GUARDED)
    inner = pkg / '_probe_inner.py'
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    env.update(FO_NUMBA_CACHE_DIR=str(tmp_path / 'cache'), PYTHONPATH=str(where))

    def run():
        r = subprocess.run([sys.executable, '-m', 'fo_robot_sim._probe_outer'], capture_output=True,
                           text=True, timeout=300, env=env, cwd=where)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    inner.write_text('import numba\n\n\n@numba.njit\ndef scale(x):\n    return 2.0 * x\n')
    first = run()
    assert first['v'] == 5.0 and first['misses'] >= 1
    second = run()
    assert second['v'] == 5.0 and second['hits'] >= 1 and second['misses'] == 0
    inner.write_text('import numba\n\n\n@numba.njit\ndef scale(x):\n    return 3.0 * x\n')
    third = run()                      # stale code would still give 5.0
    assert third['v'] == 7.0 and third['misses'] >= 1


def test_a_forced_form_has_a_generation_of_its_own():
    """``FO_FAST_IR`` / ``FO_PLANT_HALVES`` fix a kernel's form at compile time and numba's
    cache does not key on them: a forced form must never load (or overwrite) the other form's
    entries. An unregistered variable is refused."""
    code = 'from fo_robot_sim.numba_cache import generation; print(generation())'
    env = {k: v for k, v in os.environ.items() if k not in nc.FORM_VARS}
    assert set(nc.FORM_VARS) == {'FO_FAST_IR', 'FO_PLANT_HALVES'}
    for var, tag in nc.FORM_VARS.items():
        gens = {}
        for force in (None, '0', '1'):
            e = dict(env, **({var: force} if force else {}))
            r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                               timeout=120, env=e)
            assert r.returncode == 0, r.stderr
            gens[force] = r.stdout.strip()
        assert gens[None] == nc.generation() or any(v in os.environ for v in nc.FORM_VARS)
        assert gens['0'] == gens[None] + f'-{tag}0' and gens['1'] == gens[None] + f'-{tag}1'
    import pytest
    with pytest.raises(KeyError, match='FORM_VARS'):
        nc.forced_form('FO_NOT_A_FORM', lambda: True)

"""The packages of another git revision, for A/B benchmarks (``bench_graph.py --rev``,
``bench_engine.py --baseline``): its ``src/`` exported with ``git archive``, and the PYTHONPATH
that puts them ahead of this tree's editable installs (sys.path wins over their finders)."""
from __future__ import annotations

import os
import subprocess
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ('fo_robot_sim', 'fo_controllers', 'fo_tuner')


def export_src(rev: str, dest: str | None = None) -> str:
    """``src/`` of git revision ``rev`` under ``dest`` (default: a new temporary folder, left
    for the caller); returns the exported ``src`` folder."""
    dest = dest or tempfile.mkdtemp(prefix='fo_ros_rev_')
    archive = subprocess.run(['git', '-C', ROOT, 'archive', rev, 'src'], capture_output=True,
                             check=True).stdout
    subprocess.run(['tar', '-x', '-C', dest], input=archive, check=True)
    return os.path.join(dest, 'src')


def pythonpath(src: str, inherit: bool = False) -> str:
    """PYTHONPATH with the three packages of an exported ``src`` first (then the current
    PYTHONPATH when ``inherit``)."""
    parts = [os.path.join(src, p) for p in PACKAGES]
    if inherit and os.environ.get('PYTHONPATH'):
        parts.append(os.environ['PYTHONPATH'])
    return os.pathsep.join(parts)

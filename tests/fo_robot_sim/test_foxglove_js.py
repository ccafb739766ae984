"""Every message of a bag decodes with Foxglove's own JavaScript libraries (issue #12.4):
@mcap/core (MCAP records and zstd chunks, CRCs validated), @foxglove/rosmsg (the ros2msg schema
texts) and @foxglove/rosmsg2-serialization (CDR), as the Foxglove app reads a bag.

The npm packages (pinned below) are installed once into a cache folder,
``$FO_ROS_NPM_CACHE`` or ``~/.cache/fo-ros/foxglove-js`` (~10 s the first time, then ~1 s).
Skipped when node/npm are missing or the install fails (no network); the decoder script is
``tests/tools/foxglove_decode.cjs`` (``node tests/tools/foxglove_decode.cjs CACHE FILE.mcap``).
"""
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

from fo_robot_sim import bag  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / 'tests' / 'tools' / 'foxglove_decode.cjs'
PACKAGES = {'@mcap/core': '2.2.2', '@foxglove/rosmsg': '5.0.5',
            '@foxglove/rosmsg2-serialization': '3.1.0', 'fzstd': '0.1.1'}


def _npm_cache() -> Path:
    if not (shutil.which('node') and shutil.which('npm')):
        pytest.skip('node/npm not installed')
    d = Path(os.environ.get('FO_ROS_NPM_CACHE',
                            Path.home() / '.cache' / 'fo-ros' / 'foxglove-js')).expanduser()
    want = json.dumps(PACKAGES, sort_keys=True)
    stamp = d / 'fo-ros-packages.json'
    if stamp.is_file() and stamp.read_text() == want and (d / 'node_modules').is_dir():
        return d
    d.mkdir(parents=True, exist_ok=True)
    (d / 'package.json').write_text(json.dumps({'name': 'fo-ros-foxglove-js', 'private': True,
                                                'dependencies': PACKAGES}, indent=1))
    try:
        r = subprocess.run(['npm', 'install', '--no-audit', '--no-fund', '--loglevel=error'],
                           cwd=d, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.skip('npm install timed out (offline?)')
    if r.returncode != 0:
        pytest.skip(f'npm install failed (offline?): {r.stderr[-300:]}')
    stamp.write_text(want)
    return d


def _decode(cache: Path, mcap: Path) -> dict:
    r = subprocess.run(['node', str(SCRIPT), str(cache), str(mcap)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _graph_like_bag(d: Path) -> Path:
    """One message of every type the graph records, plus the 3D scene of 0.3 s of joint states."""
    from builtin_interfaces.msg import Time
    from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterValue
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    with bag.BagWriter(d) as w:
        for k in range(300):
            t = k * 1_000_000
            js = JointState(name=['joint_1', 'joint_2', 'joint_3'], position=[0.1 * k, 0.2, 0.3],
                            velocity=[1.0, 2.0, 3.0], effort=[])
            js.header.stamp = Time(sec=0, nanosec=t)
            w.write('/joint_states', js, t)
            w.write('/fo_reference/joint_reference', js, t)
            w.write('/clock', Clock(clock=Time(sec=0, nanosec=t)), t)
            w.write('/effort_controller/commands', Float64MultiArray(data=[1.0, -2.0, k]), t)
        w.write('/fo_sim/status', String(data='{"state": "done"}'), t)
        w.write('/rosout', Log(name='fo_sim', msg='hello', level=20), t)
        w.write('/parameter_events', ParameterEvent(node='/fo_controller', changed_parameters=[
            Parameter(name='Kp', value=ParameterValue(type=8, double_array_value=[1.0, 2.0]))]), t)
    return next(d.glob('*.mcap'))


def test_every_message_decodes_with_foxglove_libraries(tmp_path):
    cache = _npm_cache()
    f = _graph_like_bag(tmp_path / 'fox')
    out = _decode(cache, f)
    assert out['schemas_failed'] == {}
    assert out['failed'] == 0, out
    expected = {}
    for topic, _, _ in bag.read_bag(f.parent, decode='raw'):
        expected[topic] = expected.get(topic, 0) + 1
    assert {t: v['count'] for t, v in out['topics'].items() if v['count']} == expected
    assert out['messages'] == sum(expected.values())
    for topic in ('/tf', '/tf_static', '/robot_description', '/fo_scene/wrist_path'):
        assert out['topics'][topic]['count'] >= 1, topic
    # and the decoder does fail on a damaged payload (a Float64MultiArray of one byte)
    with bag.BagWriter(tmp_path / 'bad2', compression='none', scene=False) as w:
        w.write_serialized('/effort_controller/commands', b'\x00\x01\x00\x00\x05', 0,
                           type_name='std_msgs/msg/Float64MultiArray')
    bad = next((tmp_path / 'bad2').glob('*.mcap'))
    res = _decode(cache, bad)
    assert res['failed'] == 1

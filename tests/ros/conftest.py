"""Shared set-up of the ROS graph tests: real DDS between processes, localhost-only discovery,
a ROS_DOMAIN_ID per test module (derived from the pytest process id, so concurrent test runs on
one machine do not see each other either)."""
import contextlib
import os
import time

import pytest

os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('PYTHONUNBUFFERED', '1')

_BASE = 30 + (os.getpid() % 17) * 4           # 30 .. 101 (outside the ephemeral port range)
_MODULE_OFFSET = {'test_graph': 0, 'test_bringup': 1, 'test_bench': 2}


def domain_for(module_name: str) -> int:
    return _BASE + _MODULE_OFFSET.get(module_name.rsplit('.', 1)[-1], 3)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if 'tests/ros/' in str(item.fspath).replace(os.sep, '/'):
            item.add_marker(pytest.mark.ros)


@pytest.fixture(scope='module')
def ros_domain(request):
    """Set this module's ROS_DOMAIN_ID (before any rclpy context of the module is created)."""
    old = os.environ.get('ROS_DOMAIN_ID')
    dom = domain_for(request.module.__name__)
    os.environ['ROS_DOMAIN_ID'] = str(dom)
    yield dom
    if old is None:
        os.environ.pop('ROS_DOMAIN_ID', None)
    else:
        os.environ['ROS_DOMAIN_ID'] = old


def _read_until(proc, marker, timeout=150.0):
    """The lines a child process prints (stdout + stderr) until one contains ``marker``, it
    exits, or ``timeout`` s pass; asserts the marker came (the output is the message)."""
    lines = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if marker in line:
            break
    assert any(marker in ln for ln in lines), ''.join(lines)
    return lines


@pytest.fixture(scope='session')
def read_until():
    """:func:`_read_until`: wait for a line of a started graph (``fo-bringup``'s 'running:')."""
    return _read_until


@contextlib.contextmanager
def _ros_node(domain, name):
    """(node, FastExecutor) of a node of the test's own on ``domain``, in a context (a DDS
    participant) of its own; everything shut down after the block."""
    import rclpy
    from fo_robot_sim.nodes.common import FastExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    ex = FastExecutor([node], context=ctx)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope='session')
def ros_node():
    """:func:`_ros_node`: ``with ros_node(domain, name) as (node, ex):``."""
    return _ros_node

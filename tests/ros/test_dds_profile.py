"""fo-ros's Fast DDS profile reaches the processes that start through ``init_rclpy`` (every node,
the bring-up, the container): a reliable publisher's messages are acknowledged within about a
heartbeat (0.1 s) instead of Fast DDS's 3 s, which is what lets a recorder get back what it
lost on the way before a bag closes (fo_robot_sim.dds)."""
import os
import subprocess
import sys
import time

import pytest

SUB = r'''
import time
from std_msgs.msg import String
from fo_robot_sim.nodes import common
import rclpy
common.init_rclpy()
n = rclpy.create_node('fo_ack_sub')
n.create_subscription(String, '/fo_ack_test', lambda m: None, 10)
end = time.time() + 40
while time.time() < end and rclpy.ok():
    rclpy.spin_once(n, timeout_sec=0.05)
'''
PUB = r'''
import time, json, sys
from rclpy.duration import Duration
from std_msgs.msg import String
from fo_robot_sim.nodes import common
import rclpy
common.init_rclpy()
n = rclpy.create_node('fo_ack_pub')
p = n.create_publisher(String, '/fo_ack_test', 10)
end = time.time() + 30
while p.get_subscription_count() < 1 and time.time() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
time.sleep(1.0)
waits = []
for _ in range(int(sys.argv[1])):
    p.publish(String(data='x'))
    t = time.perf_counter()
    ok = p.wait_for_all_acked(Duration(seconds=6))
    waits.append(time.perf_counter() - t if ok else 99.0)
    time.sleep(0.2)
print(json.dumps(waits))
'''


def _ack_waits(env, n):
    sub = subprocess.Popen([sys.executable, '-c', SUB], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, '-c', PUB, str(n)], env=env, capture_output=True,
                             text=True, timeout=90)
        assert out.returncode == 0, out.stderr
        import json
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        sub.kill()
        sub.wait()


def test_init_rclpy_gives_the_writers_a_100_ms_heartbeat(ros_domain):
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        pytest.skip('a Fast DDS profile')
    base = {k: v for k, v in os.environ.items()
            if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                         'FO_FASTDDS_PROFILE')}
    base['ROS_DOMAIN_ID'] = str(ros_domain)
    ours = _ack_waits(base, 4)
    assert max(ours) < 0.6, ours                      # ~0.1 s: one heartbeat
    default = _ack_waits(dict(base, FO_FASTDDS_PROFILE='0'), 2)
    assert min(default) > 0.6, default                # Fast DDS's 3 s heartbeat

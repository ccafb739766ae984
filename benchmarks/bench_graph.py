"""Real-time factor of lockstep episodes through the ROS 2 node graph (separate processes, DDS).

    python benchmarks/bench_graph.py [--duration 12] [--episodes 3] [--controller PID]
                                     [--disturbance] [--domain 77] [--pingpong]

Starts the graph (fo_tuner.graph_eval -> fo_robot_sim.bringup.Graph) on its own ROS_DOMAIN_ID,
runs the episodes, and prints per episode the real-time factor (sim seconds / wall seconds,
measured from the simulator's start to its 'done' status) and the simulator's own timing
breakdown (mean wait for the command = the round trip through the controller, and the cost of
its publishes), then the median. ``--pingpong`` first measures a bare two-process JointState
ping-pong with the same executor and raw CDR (the floor the graph cannot beat on this machine).
Compare numbers only from the same machine and load (``uptime`` is printed).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

PING = r'''
import sys, time, os
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from fo_robot_sim.nodes.common import (FastExecutor, JointStateCodec, QOS_STREAM, decode_stamp,
                                       init_rclpy)
role, n = sys.argv[1], int(sys.argv[2])
init_rclpy()
node = Node('bench_' + role)
codec = JointStateCodec()
pub = node.create_publisher(JointState, 'bench_' + ('ping' if role == 'a' else 'pong'), QOS_STREAM)
state = {'k': 0, 't0': None, 'last': time.monotonic()}
def cb(data):
    k = decode_stamp(data)
    if role == 'b':
        pub.publish(codec.encode(k)); return
    if k != state['k']:
        return
    state['last'] = time.monotonic()
    if k == 0:
        state['t0'] = time.perf_counter()
    if k == n:
        print('%.0f' % (n / (time.perf_counter() - state['t0'])), flush=True); os._exit(0)
    state['k'] = k + 1
    pub.publish(codec.encode(k + 1))
node.create_subscription(JointState, 'bench_' + ('pong' if role == 'a' else 'ping'), cb, QOS_STREAM,
                         raw=True)
ex = FastExecutor([node])
end = time.monotonic() + 60
while time.monotonic() < end:
    ex.spin_once(0.05)
    if role == 'a' and time.monotonic() - state['last'] > 0.3:
        state['last'] = time.monotonic(); pub.publish(codec.encode(state['k']))
'''


def pingpong(n=5000):
    env = dict(os.environ)
    b = subprocess.Popen([sys.executable, '-c', PING, 'b', str(n)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        a = subprocess.run([sys.executable, '-c', PING, 'a', str(n)], env=env, capture_output=True,
                           text=True, timeout=90)
        lines = [ln for ln in a.stdout.splitlines() if ln.strip().isdigit()]
        return float(lines[-1]) if lines else float('nan')
    finally:
        b.kill()
        b.wait()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=12.0, help='sim seconds per episode')
    ap.add_argument('--episodes', type=int, default=3)
    ap.add_argument('--controller', default='PID')
    ap.add_argument('--disturbance', action='store_true')
    ap.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: 80 + pid %% 20)')
    ap.add_argument('--pingpong', action='store_true')
    args = ap.parse_args(argv)
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['ROS_DOMAIN_ID'] = str(args.domain if args.domain is not None else 80 + os.getpid() % 20)
    print('load:', os.getloadavg(), 'cpus:', os.cpu_count(), 'ROS_DOMAIN_ID', os.environ['ROS_DOMAIN_ID'])
    if args.pingpong:
        print(f'bare 2-process ping-pong (FastExecutor, raw CDR): {pingpong():.0f} round trips/s')

    import numpy as np

    from fo_tuner import graph_eval
    try:
        from fo_tuner.episode_cli import DEFAULT_GAINS
        x = np.asarray(DEFAULT_GAINS[args.controller], dtype=float).reshape(-1)
    except Exception:
        x = np.array([350, 5, 350, 350, 190, 350, 350, 350, 22], dtype=float)
    t0 = time.monotonic()
    graph_eval.session()
    print(f'graph up in {time.monotonic() - t0:.1f} s')
    rtf = []
    try:
        for i in range(args.episodes):
            r = graph_eval.evaluate_in_graph(args.controller, x, duration=args.duration,
                                             disturbance=args.disturbance)
            sess = graph_eval.session()
            tm = sess.node.status.get('timing', {})
            from std_srvs.srv import Trigger
            import json
            cs = json.loads(sess.node.call(sess.ex, Trigger, '/fo_controller/get_status').message)
            rtf.append(r['real_time_factor'])
            print(f"episode {i + 1}: {r['steps_completed']} steps in {r['wall_s']:.2f} s wall = "
                  f"{r['real_time_factor']:.2f}x real time ({r['steps_completed'] / r['wall_s']:.0f} "
                  f"steps/s); ITAE {r['itae']:.6g}; sim: round trip "
                  f"{tm.get('mean_wait_for_command_us', float('nan')):.0f} us, publish state "
                  f"{tm.get('mean_publish_state_us', float('nan')):.0f} us, clock "
                  f"{tm.get('mean_publish_clock_us', float('nan')):.0f} us, step "
                  f"{tm.get('mean_step_us', float('nan')):.0f} us; controller: state->command "
                  f"{cs.get('mean_state_to_command_us', float('nan')):.0f} us, step "
                  f"{cs.get('mean_step_us', float('nan')):.0f} us", flush=True)
    finally:
        graph_eval.shutdown()
    print(f'median real-time factor: {statistics.median(rtf):.2f}x  (load {os.getloadavg()[0]:.2f})')


if __name__ == '__main__':
    main()

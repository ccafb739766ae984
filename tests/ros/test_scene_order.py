"""The bag's 3D scene draws the reference path whatever the order in which a recorder takes the
two inputs: with the nodes composed in one process a lockstep episode can be over before the
recorder's first wake, which may then take the whole reference queue (published ahead of the
sim) before the first joint state, or every joint state before the reference."""
import numpy as np

from fo_robot_sim.bag import _Scene
from fo_robot_sim.nodes.common import JOINT_NAMES, JointStateCodec


def _messages(n):
    js, ref = JointStateCodec(JOINT_NAMES), JointStateCodec(JOINT_NAMES, frame_id='circle:1:1')
    out = {'/joint_states': [], '/fo_reference/joint_reference': []}
    for k in range(n):
        for topic, c, q in (('/joint_states', js, 0.1), ('/fo_reference/joint_reference', ref, 0.2)):
            c.q[:] = [q * np.sin(1e-3 * k), 0.3, -0.2]
            out[topic].append((k * 1_000_000, c.encode(k * 1_000_000)))
    return out


def _markers(order):
    scene = _Scene(auto=True)
    msgs = _messages(1000)
    got = {}
    for topic in order:
        for t, data in msgs[topic]:
            for out in scene.on_message(topic, data, t) or ():
                got[out[0]] = got.get(out[0], 0) + 1
    return got


def test_reference_path_whichever_input_comes_first():
    for order in (('/fo_reference/joint_reference', '/joint_states'),
                  ('/joint_states', '/fo_reference/joint_reference')):
        got = _markers(order)
        assert got.get(_Scene.TOPIC_PATH, 0) == 4, (order, got)
        assert got.get(_Scene.TOPIC_REF_PATH, 0) == 4, (order, got)

"""decode_joint_state's fast path (a layout seen before, read at its remembered offsets) gives
exactly the full decode, i.e. rclpy's deserialisation, also for messages built to collide with a
remembered layout: same length and frame_id length, other names or another split of the counts."""
import numpy as np
import pytest

from fo_robot_sim.nodes import common as c


def _msg(names, frame, pos, vel, eff, sec=7, nsec=123):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame
    m.name = list(names)
    m.position, m.velocity, m.effort = list(pos), list(vel), list(eff)
    return serialize_message(m)


def _check(data, names, frame, pos, vel, eff, sec=7, nsec=123):
    ns, fr, p, v, e = c.decode_joint_state(data)
    assert ns == sec * 1_000_000_000 + nsec and fr == frame
    for got, want in ((p, pos), (v, vel), (e, eff)):
        assert np.array_equal(got, np.asarray(want, dtype=np.float64)) and got.size == len(want)
        assert not got.flags.writeable


def test_fast_path_equals_the_full_decode():
    c._JS_LAYOUTS.clear()
    names = ('joint_1', 'joint_2', 'joint_3')
    a = _msg(names, 'circle:12:1', [1, 2, 3], [4, 5, 6], [7, 8, 9])
    _check(a, names, 'circle:12:1', [1, 2, 3], [4, 5, 6], [7, 8, 9])       # full decode, remembered
    assert len(c._JS_LAYOUTS) == 1
    b = _msg(names, 'circle:12:2', [-1, -2, -3], [0.5, 0.25, 1e300], [np.pi, 0, -0.0], sec=9, nsec=1)
    _check(b, names, 'circle:12:2', [-1, -2, -3], [0.5, 0.25, 1e300], [np.pi, 0, -0.0], 9, 1)
    assert len(c._JS_LAYOUTS) == 1                                        # the fast path served it
    # the same length and frame_id length, but other names / another split of the counts
    other = ('joint_A', 'joint_B', 'joint_C')
    _check(_msg(other, 'circle:12:3', [1, 2, 3], [4, 5, 6], [7, 8, 9]), other, 'circle:12:3',
           [1, 2, 3], [4, 5, 6], [7, 8, 9])
    for pos, vel, eff in (([1, 2, 3, 4], [5, 6], [7, 8, 9]), ([], [1, 2, 3, 4, 5, 6], [7, 8, 9]),
                          ([1, 2, 3], [4, 5, 6, 7, 8, 9], [])):
        d = _msg(names, 'circle:12:4', pos, vel, eff)
        assert len(d) == len(a)
        _check(d, names, 'circle:12:4', pos, vel, eff)


def test_codec_messages_take_the_fast_path_and_match():
    c._JS_LAYOUTS.clear()
    codec = c.JointStateCodec(c.JOINT_NAMES, n_pos=0, n_vel=0, n_eff=3)
    for k in range(3):
        codec.tau[:] = [k, k + 0.5, -k]
        _check(codec.encode(k * 1_000_000), c.JOINT_NAMES, '', [], [], [k, k + 0.5, -k], 0,
               k * 1_000_000)
    assert len(c._JS_LAYOUTS) == 1


@pytest.mark.parametrize('frame', ['', 'x', 'figure_eight:12:loop:3'])
def test_big_endian_is_decoded_in_full(frame):
    import struct
    names = ('a', 'bb')
    data = bytearray(b'\x00\x00\x00\x00')             # CDR big endian
    data += struct.pack('>iI', 3, 4)
    f = frame.encode() + b'\x00'
    data += struct.pack('>I', len(f)) + f
    data += b'\x00' * ((-(len(data) - 4)) % 4)
    data += struct.pack('>I', len(names))
    for nm in names:
        data += b'\x00' * ((-(len(data) - 4)) % 4)
        b = nm.encode() + b'\x00'
        data += struct.pack('>I', len(b)) + b
    for vals in ([1.5, 2.5], [], [3.0]):
        data += b'\x00' * ((-(len(data) - 4)) % 4)
        data += struct.pack('>I', len(vals))
        if vals:
            data += b'\x00' * ((-(len(data) - 4)) % 8)
            data += struct.pack('>%dd' % len(vals), *vals)
    for _ in range(2):
        ns, fr, p, v, e = c.decode_joint_state(bytes(data))
        assert ns == 3_000_000_004 and fr == frame
        assert p.tolist() == [1.5, 2.5] and v.size == 0 and e.tolist() == [3.0]

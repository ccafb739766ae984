"""Eq. 31 disturbance against values worked out by hand."""
import math

import numpy as np
import pytest

from fo_robot_sim.disturbance import Disturbance, disturbance_torque

SIN2 = 0.9092974268256817      # sin(2)
SIN5 = -0.9589242746631385     # sin(5)


def test_zero_before_two_seconds():
    t = np.array([0.0, 0.5, 1.0, 1.999, 2.0 - 1e-12])
    np.testing.assert_array_equal(disturbance_torque(t), np.zeros((5, 3)))


def test_values_by_hand():
    np.testing.assert_allclose(disturbance_torque(2.0),
                               [250 * SIN2 + 250, 350 * SIN2 + 350, 450 * SIN2 + 450], rtol=1e-14)
    np.testing.assert_allclose(disturbance_torque(2.0), [477.32435670642044, 668.2541, 859.18384],
                               rtol=1e-6)
    np.testing.assert_allclose(disturbance_torque(5.0),
                               [250 * SIN5 + 250, 350 * SIN5 + 350, 450 * SIN5 + 450], rtol=1e-14)
    # sin(t) = -1 at t = 3 pi / 2: zero torque; sin(t) = +1 at t = 5 pi / 2: twice the amplitude
    np.testing.assert_allclose(disturbance_torque(1.5 * math.pi), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(disturbance_torque(2.5 * math.pi), [500, 700, 900], rtol=1e-14)
    # sin(t) = 0 at t = pi: the offset
    np.testing.assert_allclose(disturbance_torque(math.pi), [250, 350, 450], rtol=1e-13)


def test_shapes_and_sign():
    assert disturbance_torque(3.0).shape == (3,)
    t = np.arange(12000) * 1e-3
    d = disturbance_torque(t)
    assert d.shape == (12000, 3)
    assert disturbance_torque(t.reshape(4, 3000)).shape == (4, 3000, 3)
    assert np.all(d >= 0)                            # amplitude = offset: never negative
    assert np.all(d[t < 2] == 0) and np.all(d[t >= 2, 2] > 0)
    # step at t = 2 s from 0 to A (sin 2 + 1)
    k = 2000
    assert t[k] == 2.0 and d[k - 1, 0] == 0.0 and d[k, 0] == pytest.approx(250 * (SIN2 + 1))


def test_parameters():
    d = disturbance_torque(3.0, amplitude=(1, 2, 3), offset=(0, 0, 10), t_start=1.0, omega=2.0)
    np.testing.assert_allclose(d, [math.sin(6), 2 * math.sin(6), 3 * math.sin(6) + 10])
    assert np.all(disturbance_torque(0.9, t_start=1.0) == 0)


def test_dataclass():
    t = np.linspace(0, 12, 1201)
    dist = Disturbance()
    assert dist.enabled
    np.testing.assert_array_equal(dist.sample(t), disturbance_torque(t))
    np.testing.assert_array_equal(dist(t), disturbance_torque(t))
    off = Disturbance.off()
    assert not off.enabled
    np.testing.assert_array_equal(off.sample(t), np.zeros((1201, 3)))
    assert off.sample(5.0).shape == (3,)
    custom = Disturbance(amplitude=(1, 1, 1), offset=(0, 0, 0), t_start=0.0)
    np.testing.assert_allclose(custom.sample(t), np.sin(t)[:, None] * np.ones(3))
    assert Disturbance.from_dict(custom.as_dict()) == custom
    assert Disturbance.from_dict({}) == Disturbance()
    assert Disturbance.from_dict({'enabled': False}).enabled is False


# --- the resistible variant: Eq. 31's shape with its peak at a fraction of the rated torque ------
from fo_robot_sim.disturbance import RATED_TORQUE, eq31, eq31_amplitude, peak_from_scale  # noqa: E402


def test_eq31_as_printed_is_the_paper_series():
    t = np.arange(12000) * 1e-3
    np.testing.assert_array_equal(eq31(t), disturbance_torque(t))
    np.testing.assert_array_equal(eq31(t, None), disturbance_torque(t))


def test_eq31_peak_scales_each_joint_to_its_maximum():
    peak = np.array([63.0, 35.5, 19.0])
    np.testing.assert_allclose(eq31(2.5 * math.pi, peak), peak, rtol=1e-14)    # sin t = 1
    t = np.arange(12000) * 1e-3
    d = eq31(t, peak)
    assert np.all(d <= peak * (1 + 1e-15)) and np.all(d >= 0)
    np.testing.assert_allclose(d.max(axis=0), peak, rtol=1e-6)                 # sampled max
    assert np.all(d[t < 2] == 0)
    # same shape: each joint's series is the printed one times peak_j / (2 A_j)
    np.testing.assert_allclose(d, disturbance_torque(t) * (peak / np.array([500.0, 700.0, 900.0])),
                               rtol=1e-12, atol=1e-12)
    # a joint with peak 0 gets no disturbance
    assert np.all(eq31(t, [0.0, 1.0, 1.0])[:, 0] == 0)


def test_peak_from_scale():
    assert RATED_TORQUE == (126.0, 71.0, 38.0)
    np.testing.assert_allclose(peak_from_scale(0.5), [63.0, 35.5, 19.0])
    np.testing.assert_allclose(peak_from_scale(1.0, rated=[1, 2, 3]), [1, 2, 3])
    assert peak_from_scale(None) is None and peak_from_scale(0) is None
    for bad in (-0.1, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            peak_from_scale(bad)
    with pytest.raises(ValueError):
        peak_from_scale(0.5, rated=[1, 2])
    with pytest.raises(ValueError):
        eq31_amplitude([1.0, float('nan'), 1.0])
    with pytest.raises(ValueError):
        eq31_amplitude([1.0, -1.0, 1.0])


def test_node_peak_fraction_gives_eq31_bits():
    """/fo_disturbance's samples (one node in its own rclpy context, no graph): peak_fraction 0 is
    the printed series, > 0 the scaled one, bit for bit as fo_robot_sim.disturbance.eq31."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.parameter import Parameter

    from fo_robot_sim.nodes.disturbance import DisturbanceNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = DisturbanceNode(context=ctx)
        ks = np.array([0, 1999, 2000, 4095, 4096, 7854, 11999])
        t = np.arange(12000) * node.dt
        np.testing.assert_array_equal([node.sample(int(k)) for k in ks], eq31(t)[ks])
        r = node.set_parameters([Parameter('peak_fraction', value=0.5)])
        assert r[0].successful
        np.testing.assert_array_equal([node.sample(int(k)) for k in ks],
                                      eq31(t, peak_from_scale(0.5))[ks])
        assert not node.set_parameters([Parameter('peak_fraction', value=-1.0)])[0].successful
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)

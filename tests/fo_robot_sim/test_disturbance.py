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

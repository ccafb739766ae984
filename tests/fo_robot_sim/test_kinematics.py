"""Wrist-centre kinematics of the RX-60 against hand-derived truth."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from fo_robot_sim import kinematics as kin
from fo_robot_sim.kinematics import (BRANCHES, RX60_DH, RX60_Q_MAX, RX60_Q_MIN, RX60_TOOL,
                                     UnreachableError, branch_index, closest_branch, fk, ik,
                                     ik_branch, is_reachable, jacobian, jacobian_dot,
                                     select_branch, within_limits)

D1, A2, D3, D4 = 0.341, 0.29, 0.049, 0.31
DEG = math.pi / 180


def hand_fk(q):
    """Wrist centre from elementary geometry (independent of the D-H chain): the arm rotates about
    +z by q1; at q1 = 0 it bends about +y by q2 (shoulder) and q2 + q3 (forearm), and sits 0.049 m
    along +y from the base axis."""
    q1, q2, q3 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    r = A2 * np.sin(q2) + D4 * np.sin(q2 + q3)
    z = D1 + A2 * np.cos(q2) + D4 * np.cos(q2 + q3)
    x = np.cos(q1) * r - np.sin(q1) * D3
    y = np.sin(q1) * r + np.cos(q1) * D3
    return np.stack([x, y, z], axis=-1)


def random_q(rng, n, margin=0.0):
    lo, hi = RX60_Q_MIN + margin, RX60_Q_MAX - margin
    return lo + (hi - lo) * rng.random((n, 3))


def regular(q, tol=0.1):
    """Configurations away from the singular sets (elbow straight/folded, wrist near the base
    axis), where every branch is distinct."""
    x = fk(q)
    R = np.sqrt(np.maximum(x[..., 0] ** 2 + x[..., 1] ** 2 - D3 ** 2, 0.0))
    return (np.abs(np.sin(q[..., 2])) > tol) & (R > 0.02)


# ------------------------------------------------------------------------------------- FK
def test_constants_match_spec():
    assert RX60_DH.shape == (3, 4)
    np.testing.assert_allclose(RX60_DH[:, 2], [0.341, 0.0, 0.049])
    np.testing.assert_allclose(RX60_DH[2, 1], 0.29)
    np.testing.assert_allclose(np.degrees(RX60_DH[:, 0]), [0, -90, 0])
    np.testing.assert_allclose(np.degrees(RX60_DH[:, 3]), [0, -90, 90])
    np.testing.assert_allclose(RX60_TOOL, (math.pi / 2, 0.0, 0.31))
    np.testing.assert_allclose(np.degrees(RX60_Q_MAX), [160, 127.5, 134.5])


def test_fk_known_configurations():
    # upright
    np.testing.assert_allclose(fk([0, 0, 0]), [0, 0.049, 0.341 + 0.29 + 0.31], atol=1e-12)
    # q2 = +90 deg: arm horizontal along +x at shoulder height
    np.testing.assert_allclose(fk([0, math.pi / 2, 0]), [0.6, 0.049, 0.341], atol=1e-12)
    # q2 = -90 deg: horizontal along -x
    np.testing.assert_allclose(fk([0, -math.pi / 2, 0]), [-0.6, 0.049, 0.341], atol=1e-12)
    # q3 = +90 deg: upper arm up, forearm along +x
    np.testing.assert_allclose(fk([0, 0, math.pi / 2]), [0.31, 0.049, 0.631], atol=1e-12)
    # q1 = +90 deg turns the offset from +y to -x
    np.testing.assert_allclose(fk([math.pi / 2, 0, 0]), [-0.049, 0, 0.941], atol=1e-12)
    # q1 = 90, q2 = 90: arm along +y
    np.testing.assert_allclose(fk([math.pi / 2, math.pi / 2, 0]), [-0.049, 0.6, 0.341], atol=1e-12)


def test_fk_frames_axes():
    frames = kin.fk_frames(np.zeros(3))
    np.testing.assert_allclose(frames[0][:3, 2], [0, 0, 1], atol=1e-12)      # z1 = +z
    np.testing.assert_allclose(frames[1][:3, 2], [0, 1, 0], atol=1e-12)      # z2 = +y
    np.testing.assert_allclose(frames[2][:3, 2], [0, 1, 0], atol=1e-12)      # z3 = +y
    np.testing.assert_allclose(frames[2][:3, 3], [0, 0.049, 0.631], atol=1e-12)
    for T in frames:   # proper rotations
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_fk_matches_hand_geometry_random_batched():
    rng = np.random.default_rng(1)
    q = rng.uniform(-math.pi, math.pi, (4, 50, 3))
    x = fk(q)
    assert x.shape == (4, 50, 3)
    np.testing.assert_allclose(x, hand_fk(q), atol=1e-12)


def test_arm_like_object_and_explicit_tables():
    q = np.array([0.2, -0.4, 1.1])
    arm = SimpleNamespace(dh=np.array(RX60_DH), tool=RX60_TOOL, q_min=RX60_Q_MIN, q_max=RX60_Q_MAX)
    np.testing.assert_array_equal(fk(q, arm), fk(q))
    np.testing.assert_array_equal(fk(q, RX60_DH, RX60_TOOL), fk(q))
    np.testing.assert_array_equal(ik(fk(q), arm), ik(fk(q)))
    np.testing.assert_array_equal(jacobian(q, arm), jacobian(q))
    with pytest.raises(ValueError):
        fk(q, np.zeros((2, 4)))
    with pytest.raises(ValueError):
        fk(np.zeros(2))


# ------------------------------------------------------------------------------------- IK
def test_fk_of_ik_on_every_branch():
    rng = np.random.default_rng(2)
    # random reachable points: shell 0.08..0.59 m around (0, 0, d1), outside the offset cylinder
    n = 4000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = np.array([0.0, 0.0, D1]) + rng.uniform(0.08, 0.59, (n, 1)) * d
    x = x[np.hypot(x[:, 0], x[:, 1]) > D3 + 1e-3]
    assert len(x) > 3000 and np.all(is_reachable(x))
    sol = ik(x)
    assert sol.shape == (len(x), 4, 3)
    assert np.all(np.isfinite(sol))
    assert np.all(np.abs(sol) <= math.pi)
    err = np.abs(fk(sol) - x[:, None, :]).max()
    assert err < 1e-9, err
    # branches distinct in joint space (away from singular sets) and correctly labelled
    idx = branch_index(sol)
    ok = regular(sol[:, 0], 0.05)
    np.testing.assert_array_equal(idx[ok], np.broadcast_to(np.arange(4), idx[ok].shape))


def test_ik_of_fk_contains_q():
    rng = np.random.default_rng(3)
    q = random_q(rng, 3000)
    q = q[regular(q)]
    sol = ik(fk(q))
    d = np.abs(kin.wrap_angle(sol - q[:, None, :])).max(axis=-1)       # (n, 4)
    assert d.min(axis=1).max() < 1e-9
    # ... on the branch branch_index says
    b = branch_index(q)
    np.testing.assert_array_less(d[np.arange(len(q)), b], 1e-9)
    # closest_branch recovers q from a perturbed guess
    best, bi = closest_branch(sol, q + 0.01 * rng.standard_normal(q.shape), return_index=True)
    np.testing.assert_allclose(best, q, atol=1e-9)
    np.testing.assert_array_equal(bi, b)


def test_ik_special_points_and_singular_sets():
    # upright zero: on the branch boundaries, but q = 0 is among the solutions
    sol = ik(fk(np.zeros(3)))
    assert np.abs(sol).max(axis=-1).min() < 1e-7
    # stretched horizontally along +x: both elbows coincide at q3 = 0
    sol = ik([0.6, 0.049, 0.341])
    np.testing.assert_allclose(sol[0], [0, math.pi / 2, 0], atol=1e-6)
    np.testing.assert_allclose(sol[1], [0, math.pi / 2, 0], atol=1e-6)


def test_branch_naming():
    q = np.array([0.3, 0.5, 0.8])
    sol = ik(fk(q))
    np.testing.assert_allclose(sol[BRANCHES.index('left_up')], q, atol=1e-12)
    np.testing.assert_allclose(ik_branch(fk(q), 'left_up'), q, atol=1e-12)
    assert kin.branch_name(q) == 'left_up'
    # left_down: same q1, elbow bent the other way (q3 < 0)
    ld = select_branch(sol, 'left_down')
    assert ld[0] == pytest.approx(q[0]) and ld[2] == pytest.approx(-q[2])
    # elbow up: the elbow lies above the shoulder->wrist line (forward reach, target in front)
    sh = np.array([0, D3, D1])
    for name, above in (('left_up', True), ('left_down', False)):
        qq = select_branch(sol, name)
        elbow = kin.fk_frames(qq)[2][:3, 3]
        w = fk(qq)
        s_e = np.dot(elbow - sh, w - sh) / np.dot(w - sh, w - sh)
        line_z = (sh + s_e * (w - sh))[2]
        assert (elbow[2] > line_z) == above
    # right branches: joint 1 turned by ~180 deg, reaching backwards over the shoulder
    for name in ('right_up', 'right_down'):
        qr = select_branch(sol, name)
        assert abs(kin.wrap_angle(qr[0] - q[0])) > math.radians(150)
    assert select_branch(sol, 'right_up')[2] < 0 < select_branch(sol, 'right_down')[2]
    assert select_branch(sol, 2) is not None
    with pytest.raises(ValueError):
        select_branch(sol, 'elbow_sideways')
    with pytest.raises(ValueError):
        select_branch(sol, 4)


def test_unreachable_raises_and_nan_mode():
    cases = {
        'too far': [0.7, 0.0, 0.341],
        'far above': [0.0, 0.049, 1.0],
        'inside offset cylinder': [0.0, 0.0, 0.6],
        'at the shoulder': [0.0, 0.049, 0.341],
    }
    for what, x in cases.items():
        assert not is_reachable(x), what
        with pytest.raises(UnreachableError):
            ik(x)
    assert issubclass(UnreachableError, ValueError)
    x = np.array([[0.3, 0.1, 0.5], [0.7, 0.0, 0.341], [0.3, -0.2, 0.2]])
    with pytest.raises(UnreachableError, match='1 point'):
        ik(x)
    sol = ik(x, unreachable='nan')
    assert np.all(np.isnan(sol[1])) and np.all(np.isfinite(sol[[0, 2]]))
    with pytest.raises(ValueError):
        ik(x, unreachable='ignore')
    # boundary: the fully stretched arm is reachable
    assert is_reachable([0.0, 0.049, 0.941], all_branches=True)
    assert np.all(np.isfinite(ik([0.6, 0.049, 0.341])))
    # just beyond the reach
    assert not is_reachable([0.6 + 1e-6, 0.049, 0.341])


def test_joint_limit_mask():
    q = np.array([0.3, 0.5, 0.8])
    sol, ok = ik(fk(q), return_mask=True)
    assert ok.shape == (4,)
    np.testing.assert_array_equal(ok, within_limits(sol))
    assert ok[0]
    # a point behind the robot, low: the backward branches need q2 beyond +-127.5 deg sometimes
    rng = np.random.default_rng(4)
    qq = rng.uniform(-math.pi, math.pi, (500, 3))
    sol, ok = ik(fk(qq), return_mask=True)
    np.testing.assert_array_equal(
        ok, np.all((sol >= RX60_Q_MIN) & (sol <= RX60_Q_MAX), axis=-1))
    assert ok.any() and not ok.all()
    tight = ik(fk(q), return_mask=True, q_min=-0.1 * np.ones(3), q_max=0.1 * np.ones(3))[1]
    assert not tight.any()


def test_general_puma_geometry_closed_form():
    """The closed form handles the PUMA-like family (a0, a1, a3 offsets, alpha1 = +90 deg)."""
    dh = np.array([[0.0, 0.05, 0.40, 0.1],
                   [math.pi / 2, 0.07, 0.02, -0.3],
                   [0.0, 0.35, -0.11, 0.4]])
    tool = (-math.pi / 2, 0.03, 0.28)
    rng = np.random.default_rng(5)
    q = rng.uniform(-math.pi, math.pi, (2000, 3))
    x = fk(q, dh, tool)
    assert np.all(is_reachable(x, dh, tool))
    assert not np.all(is_reachable(x, dh, tool, all_branches=True))    # a1 != 0: one side only
    sol = ik(x, dh, tool)
    fin = np.isfinite(sol).all(axis=-1)
    assert fin.any(axis=1).all() and fin.mean() > 0.5
    assert np.nanmax(np.abs(fk(sol, dh, tool) - x[:, None])) < 1e-9
    d = np.nanmin(np.abs(kin.wrap_angle(sol - q[:, None])).max(axis=-1), axis=1)
    assert np.quantile(d, 0.99) < 1e-8
    with pytest.raises(ValueError):
        ik(x[0], np.array([[0.3, 0, 0.4, 0], [-math.pi / 2, 0, 0, 0], [0, 0.3, 0, 0]]), tool)


# ------------------------------------------------------------------------------------- Jacobian
def _fd_jac(q, h=1e-6):
    cols = []
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        cols.append((fk(q + e) - fk(q - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(6)
    q = rng.uniform(-math.pi, math.pi, (200, 3))
    J = jacobian(q)
    assert J.shape == (200, 3, 3)
    np.testing.assert_allclose(J, _fd_jac(q), atol=1e-8)
    # at the upright zero: joint 1 moves the offset wrist along -x, joint 2/3 along +x
    np.testing.assert_allclose(jacobian(np.zeros(3)),
                               [[-0.049, 0.6, 0.31], [0, 0, 0], [0, 0, 0]], atol=1e-12)


def test_jacobian_dot_matches_finite_differences():
    rng = np.random.default_rng(7)
    q = rng.uniform(-math.pi, math.pi, (200, 3))
    dq = rng.uniform(-3, 3, (200, 3))
    h = 1e-6
    fd = (jacobian(q + h * dq) - jacobian(q - h * dq)) / (2 * h)
    np.testing.assert_allclose(jacobian_dot(q, dq), fd, atol=1e-7)
    np.testing.assert_array_equal(jacobian_dot(q, np.zeros_like(dq)), 0.0)


def test_agrees_with_model_arm():
    """The shipped Arm (data/rx60.yaml) has the same geometry and the same frames."""
    from fo_robot_sim import model
    arm = model.Arm.rx60()
    np.testing.assert_allclose(arm.dh, RX60_DH, atol=1e-15)
    np.testing.assert_allclose(arm.tool, RX60_TOOL, atol=1e-15)
    np.testing.assert_allclose(arm.q_max, RX60_Q_MAX, atol=1e-15)
    q = np.random.default_rng(8).uniform(-3, 3, (100, 3))
    np.testing.assert_allclose(arm.frames(q), np.stack(kin.fk_frames(q, arm), axis=-3), atol=1e-12)
    np.testing.assert_allclose(fk(q, arm), fk(q), atol=0)

"""Tests of fo_robot_sim.urdf (Arm.urdf) and the fo-urdf command."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fo_robot_sim import Arm
from fo_robot_sim.cli import urdf_main
from fo_robot_sim.model import DEFAULT_YAML
from fo_robot_sim.urdf import matrix_from_rpy, rpy_from_matrix


@pytest.fixture(scope='module')
def arm():
    return Arm.rx60()


def _rot(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    if axis == 'x':
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 'y':
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_rpy_round_trip_including_gimbal_lock():
    rng = np.random.default_rng(0)
    mats = [_rot('x', -math.pi / 2) @ _rot('z', -math.pi / 2),     # joint 2 of the RX-60
            _rot('y', math.pi / 2), _rot('y', -math.pi / 2) @ _rot('x', 0.7), np.eye(3)]
    for _ in range(50):
        r, p, y = rng.uniform(-math.pi, math.pi, 3)
        mats.append(_rot('z', y) @ _rot('y', p / 2) @ _rot('x', r))
    for R in mats:
        np.testing.assert_allclose(matrix_from_rpy(rpy_from_matrix(R)), R, atol=1e-14)


def test_urdf_structure(arm):
    root = ET.fromstring(arm.urdf())
    assert root.tag == 'robot' and root.get('name') == arm.name
    joints = {j.get('name'): j for j in root.findall('joint')}
    links = {link.get('name'): link for link in root.findall('link')}
    assert set(links) == {'base_link', 'link_1', 'link_2', 'link_3', 'wrist_centre'}
    for i, name in enumerate(arm.joint_names):
        j = joints[name]
        assert j.get('type') == 'revolute'
        assert j.find('axis').get('xyz') == '0 0 1'
        lim = j.find('limit')
        assert float(lim.get('lower')) == arm.q_min[i]
        assert float(lim.get('upper')) == arm.q_max[i]
        assert float(lim.get('effort')) == arm.tau_max[i]
        assert float(lim.get('velocity')) == arm.dq_max[i]
        inertial = links[arm.link_names[i]].find('inertial')
        assert float(inertial.find('mass').get('value')) == arm.mass[i]
        np.testing.assert_array_equal(
            [float(x) for x in inertial.find('origin').get('xyz').split()], arm.com[i])
    tool = joints['wrist_centre_joint']
    assert tool.get('type') == 'fixed' and tool.find('child').get('link') == 'wrist_centre'
    assert tool.find('parent').get('link') == 'link_3'
    # without visuals
    assert '<visual>' not in arm.urdf(visuals=False)
    assert ET.fromstring(arm.urdf(name='other')).get('name') == 'other'


def _random_arm(seed):
    """An arm with generic D-H angles (no special rotations), to exercise the URDF writer."""
    rng = np.random.default_rng(seed)
    base = Arm.rx60().to_dict()
    for j in base['joints']:
        j['alpha_prev_deg'] = float(rng.uniform(-180, 180))
        j['theta_offset_deg'] = float(rng.uniform(-180, 180))
        j['a_prev'] = float(rng.uniform(0, 0.4))
        j['d'] = float(rng.uniform(-0.2, 0.4))
    base['tool'].update(alpha_prev_deg=float(rng.uniform(-180, 180)), a_prev=0.05, d=0.2)
    base['gravity'] = [1.0, -2.0, -9.0]
    return Arm.from_dict(base)


@pytest.mark.parametrize('which', ['rx60', 'random1', 'random2'])
def test_urdf_dynamics_and_frames_in_pinocchio(arm, which):
    import pinocchio as pin
    a = arm if which == 'rx60' else _random_arm(int(which[-1]))
    model = pin.buildModelFromXML(a.urdf())
    model.gravity.linear = np.asarray(a.gravity)
    data = model.createData()
    assert model.nq == a.n
    assert [model.names[i] for i in range(1, model.njoints)] == list(a.joint_names)
    np.testing.assert_allclose(model.lowerPositionLimit, a.q_min, rtol=1e-15)
    np.testing.assert_allclose(model.velocityLimit, a.dq_max, rtol=1e-15)
    np.testing.assert_allclose(model.effortLimit, a.tau_max, rtol=1e-15)
    rng = np.random.default_rng(3)
    fid = model.getFrameId(a.tool_name)
    for _ in range(30):
        q = rng.uniform(a.q_min, a.q_max)
        dq = rng.uniform(-a.dq_max, a.dq_max)
        ddq = rng.uniform(-30, 30, a.n)
        ref = pin.rnea(model, data, q, dq, ddq)
        tau = a.inverse_dynamics(q, dq, ddq)
        assert np.abs(tau - ref).max() < 1e-9 * np.abs(ref).max()
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(a.frames(q)[-1], data.oMf[fid].homogeneous, atol=1e-12)


def test_cli_prints_urdf(capsys, arm):
    assert urdf_main([]) == 0
    out = capsys.readouterr().out
    assert out == arm.urdf()


def test_cli_yaml_and_output(tmp_path, capsys):
    text = open(DEFAULT_YAML).read().replace('name: staubli_rx60_surrogate', 'name: my_arm')
    p = tmp_path / 'arm.yaml'
    p.write_text(text)
    out = tmp_path / 'arm.urdf'
    assert urdf_main(['--yaml', str(p), '-o', str(out), '--no-visuals']) == 0
    root = ET.fromstring(out.read_text())
    assert root.get('name') == 'my_arm' and root.find('link/visual') is None
    # a bad file: clear message, exit code 2
    p.write_text(text.replace('mass: 4.29177', 'mass: heavy'))
    assert urdf_main(['--yaml', str(p)]) == 2
    assert 'links[1].mass' in capsys.readouterr().err


def test_urdf_carries_armature(arm):
    """Armature rides on Drake-style transmissions (rotor_inertia x gear_ratio^2); the default
    zero-armature description has none."""
    from fo_robot_sim.urdf import DRAKE_NS, armature_from_urdf
    assert '<transmission' not in arm.urdf() and 'drake' not in arm.urdf()
    np.testing.assert_array_equal(armature_from_urdf(arm.urdf(), arm.joint_names), 0.0)
    a = Arm.rx60(armature=True)
    root = ET.fromstring(a.urdf())
    trs = root.findall('transmission')
    assert [t.find('joint').get('name') for t in trs] == list(a.joint_names)
    ri = [float(t.find('actuator/{%s}rotor_inertia' % DRAKE_NS).get('value')) for t in trs]
    np.testing.assert_array_equal(ri, a.armature)
    np.testing.assert_array_equal(armature_from_urdf(a.urdf(), a.joint_names), a.armature)
    # a gear ratio in someone else's file is reflected squared; a joint without one reads 0
    text = a.urdf().replace('<drake:gear_ratio value="1"/>', '<drake:gear_ratio value="2"/>', 1)
    np.testing.assert_allclose(armature_from_urdf(text, list(a.joint_names) + ['other']),
                               [4 * 0.362, 0.362, 0.0988, 0.0])

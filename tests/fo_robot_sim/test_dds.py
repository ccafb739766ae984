"""fo_robot_sim.dds: fo-ros's Fast DDS profile (100 ms writer heartbeats and 10 ms NACK
suppression, readers without resource limits of their own) and who gets it."""
import xml.etree.ElementTree as ET

from fo_robot_sim import dds


def _duration(el, ns):
    return int(el.find('p:sec', ns).text) + int(el.find('p:nanosec', ns).text) * 1e-9


def test_the_profile_is_installed_and_sets_the_writer_heartbeat_and_reader_limits():
    assert dds.PROFILE.is_file()
    root = ET.parse(dds.PROFILE).getroot()
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    writers = root.findall('p:data_writer', ns)
    assert len(writers) == 1 and writers[0].get('is_default_profile') == 'true'
    assert [c.tag.split('}')[1] for c in writers[0]] == ['times']
    times = writers[0].find('p:times', ns)
    assert [c.tag.split('}')[1] for c in times] == ['heartbeatPeriod', 'nackSupressionDuration']
    assert abs(_duration(times.find('p:heartbeatPeriod', ns), ns) - dds.HEARTBEAT_S) < 1e-12
    # NACK suppression: coalesces the event thread's wake-ups (many sends of a 1 kHz stream
    # fall within it) and stays far below a heartbeat, so that repairs are not held back
    supp = _duration(times.find('p:nackSupressionDuration', ns), ns)
    assert abs(supp - dds.NACK_SUPPRESSION_S) < 1e-12
    assert 0.001 < supp <= dds.HEARTBEAT_S / 5
    readers = root.findall('p:data_reader', ns)
    assert len(readers) == 1 and readers[0].get('is_default_profile') == 'true'
    limits = readers[0].find('p:topic/p:resourceLimitsQos', ns)
    assert {c.tag.split('}')[1]: int(c.text) for c in limits} == {
        'max_samples': 0, 'max_instances': 0, 'max_samples_per_instance': 0}   # 0: no limit
    assert [c.tag.split('}')[1] for c in readers[0]] == ['topic']
    assert len(list(root)) == 2                       # nothing else: participants, transports


def test_use_profile_sets_both_variables_and_respects_the_users_choice():
    env = {}
    assert dds.use_profile(env)
    assert env == {v: str(dds.PROFILE) for v in dds.ENV_VARS}
    assert dds.writer_heartbeat_s(env) == dds.HEARTBEAT_S
    for v in dds.ENV_VARS:                            # a user's own file wins
        env = {v: '/etc/my_profiles.xml'}
        assert not dds.use_profile(env) and env == {v: '/etc/my_profiles.xml'}
        assert dds.writer_heartbeat_s(env) == dds.FASTDDS_DEFAULT_HEARTBEAT_S
    env = {'FO_FASTDDS_PROFILE': '0'}
    assert not dds.use_profile(env) and env == {'FO_FASTDDS_PROFILE': '0'}
    assert dds.writer_heartbeat_s({}) == dds.FASTDDS_DEFAULT_HEARTBEAT_S

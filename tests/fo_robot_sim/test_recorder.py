"""fo_robot_sim.bringup.Recorder.drain: a bag is closed only when its per-step topics hold every
simulator step, waiting for reliable messages that the writers resend at their next heartbeat
(a lockstep graph outruns the recorder, and what is lost on the way comes back only then)."""
import time

import pytest

from fo_robot_sim import bringup
from fo_robot_sim.bringup import Recorder


class _Feed:
    """A stand-in executor: each spin_once delivers the scripted messages whose time has come."""

    def __init__(self, rec, script):
        self.rec, self.script, self.t0 = rec, sorted(script), time.monotonic()

    def spin_once(self, timeout):
        time.sleep(min(timeout, 0.01))
        now = time.monotonic() - self.t0
        while self.script and self.script[0][0] <= now:
            _, topic, n = self.script.pop(0)
            self.rec.counts[topic] = self.rec.counts.get(topic, 0) + n
            self.rec.last_rx = time.monotonic()


@pytest.fixture
def rec(tmp_path):
    r = Recorder(None, tmp_path / 'bag')
    r.subs = {'/clock': None, '/joint_states': None, '/fo_sim/tick': None}
    r.counts = {t: 0 for t in r.subs}
    r.last_rx = time.monotonic()
    yield r
    r.writer.close()


def test_a_complete_bag_is_closed_after_a_short_quiet(rec):
    ex = _Feed(rec, [(0.05, '/clock', 1000), (0.05, '/joint_states', 1000), (0.1, '/fo_sim/tick', 10)])
    t = time.monotonic()
    assert rec.drain(ex, steps=1000)
    assert time.monotonic() - t < 1.5 and rec.resend_wait_s == 0.0


def test_an_incomplete_bag_waits_for_the_resent_tail_and_one_heartbeat_of_quiet(rec, monkeypatch):
    monkeypatch.setattr(bringup, '_resend_quiet_s', lambda: 0.6)
    # the tail of /clock comes back 1 s later (a writer's heartbeat), another topic's later still
    ex = _Feed(rec, [(0.05, '/clock', 900), (0.05, '/joint_states', 1000),
                     (1.0, '/clock', 100), (1.3, '/fo_sim/tick', 2)])
    t = time.monotonic()
    assert rec.drain(ex, steps=1000)
    took = time.monotonic() - t
    assert rec.counts == {'/clock': 1000, '/joint_states': 1000, '/fo_sim/tick': 2}
    assert took >= 1.3 + 0.6 and rec.resend_wait_s >= 1.3 + 0.6


def test_a_bag_that_never_completes_gives_up_at_the_timeout(rec):
    ex = _Feed(rec, [(0.05, '/clock', 999), (0.05, '/joint_states', 1000)])
    t = time.monotonic()
    assert not rec.drain(ex, steps=1000, timeout=1.0)
    assert 1.0 <= time.monotonic() - t < 2.0


def test_without_steps_the_drain_ends_at_the_first_quiet(rec):
    ex = _Feed(rec, [(0.05, '/clock', 5)])
    t = time.monotonic()
    assert rec.drain(ex)
    assert time.monotonic() - t < 1.0

"""Tests of fo_tuner.montecarlo: the seeded sampler, the runner against single episodes, the
statistics and the plot (N = 16 plants, short episodes)."""
import json

import numpy as np
import pytest

from fo_tuner import montecarlo as MC
from fo_tuner.episode import EpisodeSpec, evaluate

BASE = EpisodeSpec(trajectory='figure_eight', duration=3.0)
GAINS = {   # soft and stiff PD-like gains: the soft ones lose to the stiff ones
    'stiff': ('PID', [[300.0, 20.0, 60.0], [300.0, 20.0, 60.0], [200.0, 10.0, 10.0]]),
    'soft': ('PID', [[30.0, 0.0, 6.0], [30.0, 0.0, 6.0], [20.0, 0.0, 1.0]]),
    'tilt': ('PTID', [[300.0, 20.0, 60.0, 50.0, 3.0], [300.0, 20.0, 60.0, 50.0, 3.0],
                      [200.0, 10.0, 10.0, 20.0, 3.0]]),
}


def test_sampler_seeded_and_in_range():
    a, b = MC.sample_plants(500, seed=3), MC.sample_plants(500, seed=3)
    for k in ('mass_scale', 'inertia_scale', 'friction_scale', 'payload', 'delay'):
        np.testing.assert_array_equal(a[k], b[k])
    c = MC.sample_plants(500, seed=4)
    assert not np.array_equal(a['mass_scale'], c['mass_scale'])
    assert a['mass_scale'].shape == a['inertia_scale'].shape == (500, 3)
    assert 0.8 <= a['mass_scale'].min() and a['mass_scale'].max() <= 1.2
    assert 0.8 <= a['inertia_scale'].min() and a['inertia_scale'].max() <= 1.2
    assert 0.0 <= a['friction_scale'].min() and a['friction_scale'].max() <= 2.0
    assert 0.0 <= a['payload'].min() and a['payload'].max() <= 2.5
    assert set(np.unique(a['delay'])) == {0, 1, 2}
    # independent per link, and the first draws do not depend on n
    assert abs(np.corrcoef(a['mass_scale'][:, 0], a['mass_scale'][:, 1])[0, 1]) < 0.15
    np.testing.assert_array_equal(MC.sample_plants(16, seed=3)['payload'], a['payload'][:16])
    with pytest.raises(ValueError):
        MC.sample_plants(0)
    with pytest.raises(ValueError, match='mass_range'):
        MC.sample_plants(4, mass_range=1.5)


@pytest.fixture(scope='module')
def result():
    return MC.run_montecarlo(GAINS, n=16, seed=5, base=BASE, batch=6)


def test_runner_matches_single_episodes(result):
    """Each (controller, plant) cell is what one evaluate() of that scenario gives."""
    specs = MC.scenario_specs(result.samples, BASE)
    assert result.itae.shape == (3, 16) and result.mae.shape == (3, 16, 3)
    for i in (0, 7, 15):
        sp = specs[i]
        assert sp.friction and sp.delay == result.samples['delay'][i]
        assert sp.payload == pytest.approx(result.samples['payload'][i])
        for k, lab in enumerate(result.labels):
            ct, x = GAINS[lab]
            r = evaluate(sp, ct, np.asarray(x, float).reshape(1, -1))
            assert result.itae[k, i] == r.itae[0]
            assert result.diverged[k, i] == r.diverged[0]
            np.testing.assert_array_equal(result.mae[k, i], r.mae[0])


def test_summary_compare_and_plot(result, tmp_path):
    s = result.summary()
    json.dumps(result.to_dict())
    assert set(s) == set(GAINS)
    for lab, rec in s.items():
        assert 0.0 <= rec['success_rate'] <= 1.0
        assert rec['success_rate'] == result.success_rate(lab)
        if rec['itae'] is not None:
            assert rec['itae']['q5'] <= rec['itae']['q50'] <= rec['itae']['q95']
    c = MC.compare(result, 'stiff', 'soft')
    assert c['confirmed'] and c['p_ranksum'] < 0.05 and c['median_a'] < c['median_b']
    back = MC.compare(result, 'soft', 'stiff')
    assert not back['confirmed'] and back['p_ranksum'] > 0.5
    assert MC.compare(result, 'stiff', 'soft', metric='mae')['p_ranksum'] < 0.05
    with pytest.raises(ValueError, match='unknown label'):
        MC.compare(result, 'stiff', 'nope')
    for kind in ('violin', 'box'):
        p = MC.plot_distributions(result, tmp_path / ('mc_%s.png' % kind), kind=kind)
        assert p.stat().st_size > 1000


def test_divergence_ranks_worst():
    """A diverged plant counts as +inf in the rank-sum test, and lowers the success rate."""
    r = MC.MonteCarloResult(['a', 'b'], ['PID', 'PID'], {'n': 4},
                            itae=np.array([[1.0, 1.0, 1.0, 1.0], [0.1, 0.1, 0.1, 50.0]]),
                            mae=np.zeros((2, 4, 3)), rms_torque=np.zeros((2, 4, 3)),
                            diverged=np.array([[False] * 4, [False, True, True, True]]),
                            cost=np.zeros((2, 4)))
    assert r.success_rate('b') == 0.25
    assert np.isinf(r.values('b')[1:]).all()
    assert MC.compare(r, 'a', 'b')['p_ranksum'] < MC.compare(r, 'b', 'a')['p_ranksum']

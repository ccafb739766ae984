"""Report builder on synthetic data: every figure and table is produced, numbers in the tables are
the numbers given, and the claim tests follow the rank-sum statistics."""
import csv
import os

import numpy as np
import pytest

from fo_tuner import report

TYPES = ('PID', 'FOPID', 'PTID', 'FOPTID')
NAMES = {'PID': ['Kp', 'Ki', 'Kd'], 'FOPID': ['Kp', 'Ki', 'Kd', 'lam', 'mu'],
         'PTID': ['Kp', 'Ki', 'Kd', 'Kt', 'n'], 'FOPTID': ['Kp', 'Ki', 'Kd', 'Kt', 'lam', 'mu', 'n']}


def _data(runs=5, its=7, fopt_best=True):
    rng = np.random.default_rng(0)
    t = np.arange(0, 3, 1e-3)
    data = {'settings': {'runs': runs, 'iterations': its, 'population': 6, 'seed': 1, 'duration': 3.0},
            'types': {}, 'tests': {}, 'per_run': {}}
    for i, c in enumerate(TYPES):
        base = 10.0 - 2 * i if fopt_best else 10.0 + i
        runs_ = []
        for r in range(runs):
            h = np.sort(base + rng.random(its) * 3)[::-1]
            runs_.append({'cost': float(h[-1]), 'history': h.tolist(),
                          'params': (rng.random((3, len(NAMES[c]))) + 1).tolist()})
        data['types'][c] = {'param_names': NAMES[c], 'runs': runs_,
                            'best_run': int(np.argmin([x['cost'] for x in runs_]))}
    for test in report.TESTS:
        data['tests'][test] = {}
        data['per_run'][test] = {}
        for i, c in enumerate(TYPES):
            q_ref = np.stack([np.sin(t), np.cos(t), t * 0.1], axis=1)
            q = q_ref + 0.01 * (i + 1)
            data['tests'][test][c] = {
                'metrics': {'itae': 1.0 + i, 'mae': [0.1 * (i + 1), 0.2, 0.3], 'rms': [10.0 + i, 20.0, 30.0]},
                'series': {'t': t, 'q': q, 'q_ref': q_ref, 'u': q * 100, 'x': q[:, :3] * 0.5, 'x_ref': q_ref * 0.5}}
            tid = c in ('PTID', 'FOPTID')
            data['per_run'][test][c] = [{'itae': (1.0 if tid else 2.0) + rng.random() * 0.1,
                                         'mae': [(0.5 if tid else 1.0) + rng.random() * 0.01, 1.0,
                                                 (0.5 if tid else 1.0) + rng.random() * 0.01],
                                         'rms': [1, 2, 3]} for _ in range(runs)]
    return data


def test_every_figure_and_table(tmp_path):
    out = report.build_report(_data(), str(tmp_path))
    for f in ('convergence', 'itae_bars', 'tracking_tuning', 'tracking_trajectory', 'tracking_disturbance',
              'tracking_friction', 'task_space_tuning', 'task_space_trajectory', 'torques', 'mae_rms'):
        p = tmp_path / 'figures' / (f + '.png')
        assert p.is_file() and p.stat().st_size > 5000, f
        assert p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    for t in ('table1', 'itae', 'table3', 'tests', 'claims'):
        assert (tmp_path / 'tables' / (t + '.csv')).is_file()
    html = (tmp_path / 'index.html').read_text()
    md = (tmp_path / 'index.md').read_text()
    for f in out['figures']:
        assert f in html and f in md


def test_table_numbers_match_data(tmp_path):
    data = _data()
    report.build_report(data, str(tmp_path))
    rows = list(csv.DictReader(open(tmp_path / 'tables' / 'table1.csv')))
    assert len(rows) == 12
    for r in rows:
        c, j = r['controller'], int(r['joint']) - 1
        t = data['types'][c]
        best = t['runs'][t['best_run']]['params'][j]
        assert float(r['Kp']) == pytest.approx(best[0], rel=1e-12)
        assert float(r['MAE (rad)']) == pytest.approx(data['tests']['tuning'][c]['metrics']['mae'][j])
        assert float(r['MAE paper']) == report.PAPER_TABLE1_MAE[c][j]
    rows3 = list(csv.DictReader(open(tmp_path / 'tables' / 'table3.csv')))
    assert len(rows3) == 9
    assert float(rows3[0]['PID paper']) == report.PAPER_TABLE3_RMS['trajectory']['PID'][0]


def test_claims_follow_rank_sum():
    claims = {c['id']: c for c in report.evaluate_claims(_data(runs=8))}
    assert claims['C1']['confirmed']            # FOPTID clearly lowest by construction
    assert claims['C2']['confirmed'] and claims['C3']['confirmed']
    assert claims['C4.1']['reduction_percent'] == pytest.approx(50.0, abs=2.0)
    reversed_ = {c['id']: c for c in report.evaluate_claims(_data(runs=8, fopt_best=False))}
    assert not reversed_['C1']['confirmed']


def test_ranksum_against_scipy_reference_values():
    # Mann-Whitney U for fully separated samples of 5 and 5: U = 0, exact one-sided p = 1/C(10,5).
    u, p = report.ranksum_less([1, 2, 3, 4, 5], [6, 7, 8, 9, 10])
    assert u == 0 and p == pytest.approx(1 / 252)

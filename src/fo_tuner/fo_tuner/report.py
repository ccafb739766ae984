"""The reproduction report: figures (PNG), tables (CSV + Markdown + HTML) and the paper's claims.

Input is plain data (no rclpy, no engine): the normalised tuning summary and the robustness-test
results that :mod:`fo_tuner.reproduce` writes as JSON/NPZ.  ``build_report(data, out_dir)`` writes

* ``index.md`` and ``index.html`` (self-contained pages, relative links, no server needed),
* ``figures/*.png`` (titles, labelled axes with units, one colour per controller type),
* ``tables/*.csv`` (the numbers the pages show, for checks and spreadsheets).

Data layout (all lists are JSON-able)::

    data = {
      'settings': {...},
      'types': {ctype: {'param_names': [...],           # per joint
                        'runs': [{'cost': J, 'history': [J per iteration], 'params': [[..]*3]}],
                        'best_run': r}},
      'tests': {test: {ctype: {'metrics': {'itae', 'mae': [3], 'rms': [3], ...},
                               'series': {'t', 'q', 'q_ref', 'u', 'x', 'x_ref'}}}},   # best gains
      'per_run': {test: {ctype: [metrics of run r's best gains, r = 0..R-1]}},
    }

``series`` arrays may be numpy arrays (they are kept out of the JSON and stored as NPZ).
"""
from __future__ import annotations

import csv
import html
import math
import os
from typing import Dict, List

import numpy as np

CONTROLLER_ORDER = ('PID', 'FOPID', 'PTID', 'FOPTID')
#: One colour per controller type, used by every figure (matplotlib's tab10 first four).
COLOURS = {'PID': '#1f77b4', 'FOPID': '#ff7f0e', 'PTID': '#2ca02c', 'FOPTID': '#d62728'}
TESTS = ('tuning', 'trajectory', 'disturbance', 'friction')
TEST_TITLES = {
    'tuning': '(a) tuning trajectory',
    'trajectory': '(b) different trajectory',
    'disturbance': '(c) Eq. 31 disturbance',
    'friction': '(d) Table 2 friction',
}
TID_BASED = ('PTID', 'FOPTID')
PID_BASED = ('PID', 'FOPID')

# --- the paper's own numbers (spec section 6) --------------------------------------------------
#: Table 1, MAE per joint after tuning (units as printed in the paper, not stated there).
PAPER_TABLE1_MAE = {
    'PID': (2.0832, 3.0791, 1.9342),
    'FOPID': (1.9153, 3.0235, 1.1130),
    'PTID': (1.8705, 3.0426, 1.2832),
    'FOPTID': (1.9048, 2.9837, 1.1771),
}
#: Table 3, RMS control torque (N m) per robustness test and joint.
PAPER_TABLE3_RMS = {
    'trajectory': {'PID': (272.27, 194.05, 61.44), 'FOPID': (272.42, 183.42, 61.71),
                   'PTID': (269.77, 191.34, 57.83), 'FOPTID': (272.29, 183.00, 59.53)},
    'disturbance': {'PID': (173.16, 328.81, 48.09), 'FOPID': (154.16, 267.06, 39.81),
                    'PTID': (158.56, 245.47, 36.71), 'FOPTID': (157.07, 241.71, 35.90)},
    'friction': {'PID': (110.47, 184.68, 68.14), 'FOPID': (122.70, 141.43, 99.27),
                 'PTID': (124.78, 143.24, 74.61), 'FOPTID': (134.45, 141.68, 93.47)},
}
#: The quoted friction-test MAE reductions of TID-based controllers (joints 1 and 3), percent.
PAPER_FRICTION_MAE_REDUCTION = {0: 20.2, 2: 44.5}

ALPHA = 0.05  # significance level of the claim tests


# ------------------------------------------------------------------------------------------------
def _types(data) -> List[str]:
    return [c for c in CONTROLLER_ORDER if c in data['types']]


def _fmt(x, nd=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return '-'
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    ax = abs(float(x))
    if ax != 0 and (ax >= 1e5 or ax < 1e-3):
        return '%.3e' % x
    return ('%.' + str(nd) + 'f') % x


def _write_csv(path, header, rows):
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow(r)


# ------------------------------------------------------------------------------------------------
# statistics
def ranksum_less(a, b):
    """One-sided Wilcoxon rank-sum (Mann-Whitney U) test of "a tends to be smaller than b".

    Returns (U statistic, p-value).  scipy's exact distribution is used for small samples without
    ties, the normal approximation otherwise (scipy.stats.mannwhitneyu, method='auto')."""
    from scipy.stats import mannwhitneyu

    a = np.asarray(a, float)
    b = np.asarray(b, float)
    if a.size == 0 or b.size == 0:
        return float('nan'), float('nan')
    if np.all(a == a[0]) and np.all(b == b[0]) and a[0] == b[0]:
        return float('nan'), 1.0
    res = mannwhitneyu(a, b, alternative='less', method='auto')
    return float(res.statistic), float(res.pvalue)


def _per_run(data, test, ctypes, key, joint=None):
    vals = []
    for c in ctypes:
        for m in data.get('per_run', {}).get(test, {}).get(c, []):
            v = m[key]
            vals.append(float(v[joint]) if joint is not None else float(v if np.ndim(v) == 0 else np.sum(v)))
    return np.asarray(vals, float)


def evaluate_claims(data) -> List[Dict]:
    """The paper's claims, each tested on our runs with a one-sided rank-sum test."""
    claims = []
    types = _types(data)
    costs = {c: np.array([r['cost'] for r in data['types'][c]['runs']], float) for c in types}
    if 'FOPTID' in types and len(types) > 1:
        others = [c for c in types if c != 'FOPTID']
        ps = {}
        for c in others:
            ps[c] = ranksum_less(costs['FOPTID'], costs[c])[1]
        best_type = min(types, key=lambda c: np.min(costs[c]))
        med_best = min(types, key=lambda c: np.median(costs[c]))
        ok = all(p < ALPHA for p in ps.values())
        claims.append({
            'id': 'C1',
            'claim': 'FOPTID has the lowest J_ITAE after tuning (paper Fig. 10).',
            'evidence': 'best J_ITAE: %s; lowest median over runs: %s; one-sided rank-sum '
                        'FOPTID < X over the runs: %s' % (
                            best_type, med_best,
                            ', '.join('%s p=%.3g' % (c, p) for c, p in ps.items())),
            'confirmed': bool(ok),
            'p': ps,
        })
    for test, cid, label in (('disturbance', 'C2', 'the Eq. 31 disturbance (paper Fig. 14)'),
                             ('friction', 'C3', 'Table 2 friction (paper Figs. 15, 16)')):
        if test not in data.get('per_run', {}):
            continue
        tid = [c for c in TID_BASED if c in types]
        pidb = [c for c in PID_BASED if c in types]
        if not tid or not pidb:
            continue
        # 'cost' is J_ITAE with the divergence penalty (a diverged run's partial ITAE would flatter it)
        key = 'cost' if 'cost' in data['per_run'][test][tid[0]][0] else 'itae'
        a = _per_run(data, test, tid, key)
        b = _per_run(data, test, pidb, key)
        u, p = ranksum_less(a, b)
        claims.append({
            'id': cid,
            'claim': 'TID-based controllers (PTID, FOPTID) track better than PID-based ones '
                     '(PID, FOPID) under %s.' % label,
            'evidence': 'J_ITAE under the test (divergence penalised), median TID-based %s vs PID-based %s '
                        'over %d + %d runs; '
                        'one-sided rank-sum p=%.3g' % (_fmt(np.median(a)), _fmt(np.median(b)),
                                                        a.size, b.size, p),
            'confirmed': bool(p < ALPHA),
            'p': p,
        })
    if 'friction' in data.get('per_run', {}):
        tid = [c for c in TID_BASED if c in types]
        pidb = [c for c in PID_BASED if c in types]
        if tid and pidb:
            for j, quoted in PAPER_FRICTION_MAE_REDUCTION.items():
                a = _per_run(data, 'friction', tid, 'mae', joint=j)
                b = _per_run(data, 'friction', pidb, 'mae', joint=j)
                red = 100.0 * (1.0 - np.median(a) / np.median(b)) if np.median(b) > 0 else float('nan')
                u, p = ranksum_less(a, b)
                claims.append({
                    'id': 'C4.%d' % (j + 1),
                    'claim': 'Under friction, TID-based controllers lower the MAE of joint %d '
                             '(paper: by %.1f %%).' % (j + 1, quoted),
                    'evidence': 'our median reduction %.1f %% (TID-based %s rad vs PID-based %s rad); '
                                'one-sided rank-sum p=%.3g' % (red, _fmt(np.median(a), 6),
                                                                _fmt(np.median(b), 6), p),
                    'confirmed': bool(p < ALPHA and red > 0),
                    'reduction_percent': red,
                    'p': p,
                })
    return claims


# ------------------------------------------------------------------------------------------------
# tables
def table1(data):
    """Best gains per joint and MAE per joint per controller type, with the paper's MAE."""
    header = ['joint', 'controller', 'Kp', 'Ki', 'Kd', 'Kt', 'lam', 'mu', 'n', 'MAE (rad)',
              'MAE paper']
    rows = []
    for j in range(3):
        for c in _types(data):
            t = data['types'][c]
            best = t['runs'][t['best_run']]
            names = t['param_names']
            p = dict(zip(names, best['params'][j]))
            mae = data['tests']['tuning'][c]['metrics']['mae'][j] if 'tuning' in data.get('tests', {}) else None
            rows.append([j + 1, c] + [p.get(k) for k in ('Kp', 'Ki', 'Kd', 'Kt', 'lam', 'mu', 'n')]
                        + [mae, PAPER_TABLE1_MAE[c][j]])
    return header, rows


def table_itae(data):
    header = ['controller', 'best J_ITAE', 'mean', 'std', 'min', 'max', 'runs']
    rows = []
    for c in _types(data):
        costs = np.array([r['cost'] for r in data['types'][c]['runs']], float)
        rows.append([c, costs[data['types'][c]['best_run']], costs.mean(), costs.std(ddof=1) if costs.size > 1 else 0.0,
                     costs.min(), costs.max(), costs.size])
    return header, rows


def table3(data):
    """RMS control torque per robustness test and joint, ours beside the paper's."""
    header = ['test', 'joint'] + [x for c in _types(data) for x in (c, c + ' paper')]
    rows = []
    for test in ('trajectory', 'disturbance', 'friction'):
        if test not in data.get('tests', {}):
            continue
        for j in range(3):
            row = [test, j + 1]
            for c in _types(data):
                row += [data['tests'][test][c]['metrics']['rms'][j], PAPER_TABLE3_RMS[test][c][j]]
            rows.append(row)
    return header, rows


def table_tests(data):
    """J_ITAE and MAE per joint of the best gains in every test."""
    header = ['test', 'controller', 'cost (J_ITAE, or penalty if diverged)', 'J_ITAE', 'MAE1 (rad)',
              'MAE2 (rad)', 'MAE3 (rad)', 'RMS1 (N m)', 'RMS2 (N m)', 'RMS3 (N m)', 'diverged']
    rows = []
    for test in TESTS:
        if test not in data.get('tests', {}):
            continue
        for c in _types(data):
            m = data['tests'][test][c]['metrics']
            rows.append([test, c, m.get('cost', m['itae']), m['itae']] + list(m['mae']) + list(m['rms'])
                        + [bool(m.get('diverged', False))])
    return header, rows


# ------------------------------------------------------------------------------------------------
# figures
def _plt():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _finish(plt, fig, path, suptitle=None, dpi=100):
    """Common ending of every figure: optional overall title, tight layout, PNG, close."""
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def fig_convergence(data, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for c in _types(data):
        H = np.array([r['history'] for r in data['types'][c]['runs']], float)
        it = np.arange(H.shape[1])
        mean = H.mean(axis=0)
        ax.plot(it, mean, color=COLOURS[c], label='%s (mean of %d runs)' % (c, H.shape[0]))
        ax.fill_between(it, H.min(axis=0), H.max(axis=0), color=COLOURS[c], alpha=0.18, lw=0)
    ax.set_yscale('log')
    ax.set_xlabel('iteration')
    ax.set_ylabel('best J_ITAE so far (rad s^2)')
    ax.set_title('GWO-PSO convergence of J_ITAE (band: min..max over runs)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    _finish(plt, fig, path, dpi=110)


def fig_itae_bars(data, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    types = _types(data)
    best = []
    mean = []
    std = []
    for c in types:
        costs = np.array([r['cost'] for r in data['types'][c]['runs']], float)
        best.append(costs[data['types'][c]['best_run']])
        mean.append(costs.mean())
        std.append(costs.std(ddof=1) if costs.size > 1 else 0.0)
    x = np.arange(len(types))
    ax.bar(x - 0.2, best, 0.4, color=[COLOURS[c] for c in types], label='best run')
    ax.bar(x + 0.2, mean, 0.4, yerr=std, color=[COLOURS[c] for c in types], alpha=0.45,
           label='mean +- std over runs', capsize=4)
    ax.set_xticks(x, types)
    ax.set_ylabel('J_ITAE (rad s^2)')
    ax.set_title('J_ITAE after tuning (cf. paper Fig. 10)')
    ax.legend()
    ax.grid(True, axis='y', alpha=0.3)
    _finish(plt, fig, path, dpi=110)


def _series(data, test):
    return {c: data['tests'][test][c]['series'] for c in _types(data)
            if data['tests'].get(test, {}).get(c, {}).get('series') is not None}


def fig_joint_tracking(data, test, path):
    plt = _plt()
    S = _series(data, test)
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    ref_drawn = False
    for c, s in S.items():
        t = np.asarray(s['t'])
        q = np.asarray(s['q'])
        qr = np.asarray(s['q_ref'])
        for j in range(3):
            if not ref_drawn:
                axes[j, 0].plot(t, np.degrees(qr[:, j]), 'k--', lw=1.2, label='reference')
            axes[j, 0].plot(t, np.degrees(q[:, j]), color=COLOURS[c], lw=1, label=c)
            axes[j, 1].plot(t, np.degrees(qr[:, j] - q[:, j]), color=COLOURS[c], lw=1, label=c)
        ref_drawn = True
    for j in range(3):
        axes[j, 0].set_ylabel('q%d (deg)' % (j + 1))
        axes[j, 1].set_ylabel('e%d = q%d_ref - q%d (deg)' % (j + 1, j + 1, j + 1))
        for k in range(2):
            axes[j, k].grid(True, alpha=0.3)
    axes[2, 0].set_xlabel('time (s)')
    axes[2, 1].set_xlabel('time (s)')
    axes[0, 0].legend(fontsize=8, ncol=2)
    axes[0, 0].set_title('joint tracking')
    axes[0, 1].set_title('tracking error')
    _finish(plt, fig, path, 'Joint tracking and error, %s' % TEST_TITLES[test], dpi=100)


def fig_task_space(data, test, path):
    plt = _plt()
    S = _series(data, test)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.3))
    planes = ((0, 1, 'x', 'y'), (0, 2, 'x', 'z'), (1, 2, 'y', 'z'))
    ref_drawn = False
    for c, s in S.items():
        x = np.asarray(s['x'])
        xr = np.asarray(s['x_ref'])
        for k, (a, b, la, lb) in enumerate(planes):
            if not ref_drawn:
                axes[k].plot(xr[:, a], xr[:, b], 'k--', lw=1.4, label='desired')
            axes[k].plot(x[:, a], x[:, b], color=COLOURS[c], lw=1, label=c)
        ref_drawn = True
    for k, (a, b, la, lb) in enumerate(planes):
        axes[k].set_xlabel('%s (m)' % la)
        axes[k].set_ylabel('%s (m)' % lb)
        axes[k].set_aspect('equal', adjustable='datalim')
        axes[k].grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    _finish(plt, fig, path, 'Wrist-centre path in task space, desired vs actual, %s' % TEST_TITLES[test], dpi=100)


def fig_torques(data, path):
    plt = _plt()
    tests = [t for t in ('trajectory', 'disturbance', 'friction') if t in data.get('tests', {})]
    fig, axes = plt.subplots(3, max(len(tests), 1), figsize=(5 * max(len(tests), 1), 8), squeeze=False,
                             sharex='col')
    for k, test in enumerate(tests):
        for c, s in _series(data, test).items():
            t = np.asarray(s['t'])
            u = np.asarray(s['u'])
            for j in range(3):
                axes[j, k].plot(t, u[:, j], color=COLOURS[c], lw=0.9, label=c)
        for j in range(3):
            axes[j, k].set_ylabel('tau%d (N m)' % (j + 1))
            axes[j, k].grid(True, alpha=0.3)
        axes[0, k].set_title(TEST_TITLES[test])
        axes[2, k].set_xlabel('time (s)')
    axes[0, 0].legend(fontsize=8)
    _finish(plt, fig, path, 'Control torques of the tuned controllers (cf. paper Fig. 17)', dpi=100)


def fig_mae_rms(data, path):
    plt = _plt()
    tests = [t for t in TESTS if t in data.get('tests', {})]
    types = _types(data)
    fig, axes = plt.subplots(2, len(tests), figsize=(4.2 * len(tests), 6.5), squeeze=False)
    w = 0.8 / max(len(types), 1)
    for k, test in enumerate(tests):
        for i, c in enumerate(types):
            m = data['tests'][test][c]['metrics']
            x = np.arange(3) + (i - (len(types) - 1) / 2) * w
            axes[0, k].bar(x, m['mae'], w, color=COLOURS[c], label=c)
            axes[1, k].bar(x, m['rms'], w, color=COLOURS[c], label=c)
        for r in range(2):
            axes[r, k].set_xticks(np.arange(3), ['joint 1', 'joint 2', 'joint 3'])
            axes[r, k].grid(True, axis='y', alpha=0.3)
        axes[0, k].set_title(TEST_TITLES[test])
        axes[0, k].set_ylabel('MAE (rad)')
        axes[1, k].set_ylabel('RMS torque (N m)')
    axes[0, 0].legend(fontsize=8)
    _finish(plt, fig, path, 'MAE per joint and RMS control torque (cf. paper Figs. 13, 16)', dpi=100)


# ------------------------------------------------------------------------------------------------
def _md_table(header, rows):
    out = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for r in rows:
        out.append('| ' + ' | '.join(_fmt(v) if not isinstance(v, str) else v for v in r) + ' |')
    return '\n'.join(out)


def _html_table(header, rows):
    out = ['<table><thead><tr>' + ''.join('<th>%s</th>' % html.escape(h) for h in header) + '</tr></thead><tbody>']
    for r in rows:
        out.append('<tr>' + ''.join('<td>%s</td>' % html.escape(_fmt(v) if not isinstance(v, str) else v)
                                    for v in r) + '</tr>')
    out.append('</tbody></table>')
    return '\n'.join(out)


def build_report(data, out_dir) -> Dict[str, object]:
    """Write the report into ``out_dir``; returns {'figures': [...], 'tables': {...}, 'claims': [...]}."""
    os.makedirs(os.path.join(out_dir, 'figures'), exist_ok=True)
    os.makedirs(os.path.join(out_dir, 'tables'), exist_ok=True)
    figures = []

    def fig(name, fn, *args):
        p = os.path.join(out_dir, 'figures', name)
        fn(*args, p)
        figures.append(('figures/' + name))

    fig('convergence.png', fig_convergence, data)
    fig('itae_bars.png', fig_itae_bars, data)
    for test in TESTS:
        if _series(data, test) if test in data.get('tests', {}) else False:
            fig('tracking_%s.png' % test, fig_joint_tracking, data, test)
            if test in ('tuning', 'trajectory'):
                fig('task_space_%s.png' % test, fig_task_space, data, test)
    if any(t in data.get('tests', {}) for t in ('trajectory', 'disturbance', 'friction')):
        fig('torques.png', fig_torques, data)
    if data.get('tests'):
        fig('mae_rms.png', fig_mae_rms, data)

    tables = {'table1': table1(data), 'itae': table_itae(data), 'table3': table3(data),
              'tests': table_tests(data)}
    for name, (h, rows) in tables.items():
        _write_csv(os.path.join(out_dir, 'tables', name + '.csv'), h, rows)
    claims = evaluate_claims(data)
    _write_csv(os.path.join(out_dir, 'tables', 'claims.csv'), ['id', 'claim', 'confirmed', 'evidence'],
               [[c['id'], c['claim'], c['confirmed'], c['evidence']] for c in claims])

    s = data.get('settings', {})
    intro = ('Reproduction of the paper\'s protocol on our RX-60 surrogate model: %s, %s runs x %s '
             'iterations x population %s per controller type, objective %s on the "%s" trajectory '
             '(%s s), seed %s. Robustness tests run the best gains of each type%s. Absolute values differ '
             'from the paper (different dynamic model and reference paths); compare rankings and ratios.'
             % (s.get('optimizer', 'gwo-pso'), s.get('runs'), s.get('iterations'), s.get('population'),
                s.get('objective', 'itae'), s.get('trajectory', 'circle'), s.get('duration'), s.get('seed'),
                ' through the ROS 2 node graph in lockstep (bags under %s)' % s['bags'] if s.get('bags') else ''))
    sections = [
        ('J_ITAE after tuning', ['itae_bars.png', 'convergence.png'], ['itae']),
        ('Table 1: best gains and MAE per joint (tuning trajectory)', [], ['table1']),
        ('Tracking on the tuning trajectory (cf. Fig. 11)', ['tracking_tuning.png', 'task_space_tuning.png'], []),
        ('Different trajectory (cf. Figs. 12, 13)', ['tracking_trajectory.png', 'task_space_trajectory.png'], []),
        ('Disturbance rejection (cf. Fig. 14)', ['tracking_disturbance.png'], []),
        ('Friction (cf. Figs. 15, 16)', ['tracking_friction.png'], []),
        ('Control torques (cf. Fig. 17) and Table 3: RMS torque', ['torques.png'], ['table3']),
        ('All tests: J_ITAE, MAE and RMS of the best gains (a diverged episode\'s J_ITAE, MAE and RMS '
         'cover only the part before it left the speed bound; its cost is the penalty)', ['mae_rms.png'], ['tests']),
    ]
    md = ['# fo-ros reproduction report', '', intro, '']
    ht = ['<!doctype html><html><head><meta charset="utf-8"><title>fo-ros reproduction report</title>',
          '<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}'
          'table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #bbb;padding:2px 6px;'
          'text-align:right}th{background:#eee}img{max-width:100%;border:1px solid #ddd;margin:4px 0}'
          '.ok{color:#070}.no{color:#a00}</style></head><body>',
          '<h1>fo-ros reproduction report</h1>', '<p>%s</p>' % html.escape(intro)]
    md += ['## The paper\'s claims, tested on our runs', '']
    ht += ['<h2>The paper\'s claims, tested on our runs</h2>', '<ul>']
    for c in claims:
        verdict = 'confirmed' if c['confirmed'] else 'not confirmed'
        md.append('- **%s %s** %s — %s on our surrogate model: %s.' % (c['id'], verdict.upper(), c['claim'],
                                                                      verdict, c['evidence']))
        ht.append('<li><b class="%s">%s %s</b> %s — %s on our surrogate model: %s.</li>' % (
            'ok' if c['confirmed'] else 'no', c['id'], verdict.upper(), html.escape(c['claim']), verdict,
            html.escape(c['evidence'])))
    ht.append('</ul>')
    md.append('')
    have = set(os.path.basename(f) for f in figures)
    for title, figs, tabs in sections:
        figs = [f for f in figs if f in have]
        tabs = [t for t in tabs if tables[t][1]]
        if not figs and not tabs:
            continue
        md += ['## ' + title, '']
        ht.append('<h2>%s</h2>' % html.escape(title))
        for f in figs:
            md += ['![%s](figures/%s)' % (f, f), '']
            ht.append('<p><img src="figures/%s" alt="%s"></p>' % (f, f))
        for t in tabs:
            md += [_md_table(*tables[t]), '', '(CSV: `tables/%s.csv`)' % t, '']
            ht.append(_html_table(*tables[t]))
            ht.append('<p>CSV: <a href="tables/%s.csv">tables/%s.csv</a></p>' % (t, t))
    ht.append('</body></html>')
    with open(os.path.join(out_dir, 'index.md'), 'w') as f:
        f.write('\n'.join(md) + '\n')
    with open(os.path.join(out_dir, 'index.html'), 'w') as f:
        f.write('\n'.join(ht) + '\n')
    return {'figures': figures, 'tables': {k: v for k, v in tables.items()}, 'claims': claims}

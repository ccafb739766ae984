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
TESTS = ('tuning', 'trajectory', 'disturbance', 'disturbance_scaled', 'friction')
TEST_TITLES = {
    'tuning': '(a) tuning trajectory',
    'trajectory': '(b) different trajectory',
    'disturbance': '(c) Eq. 31 disturbance, as printed',
    'disturbance_scaled': '(c\') Eq. 31 shape at a fraction of the rated torque',
    'friction': '(d) Table 2 friction',
}
TID_BASED = ('PTID', 'FOPTID')
PID_BASED = ('PID', 'FOPID')

# --- the paper's own numbers, exactly as printed (tests/fo_tuner/test_report.py finds each one in
# the paper's text) ------------------------------------------------------------------------------
#: Table 1, MAE per joint after tuning (units as printed in the paper, not stated there).
PAPER_TABLE1_MAE = {
    'PID': (2.0832, 3.0791, 1.9342),
    'FOPID': (1.9153, 3.0235, 1.1130),
    'PTID': (1.8705, 3.0426, 1.2832),
    'FOPTID': (1.9048, 2.9837, 1.1771),
}
#: Table 3, RMS control torque (N m) per robustness test and joint.
PAPER_TABLE3_RMS = {
    'trajectory': {'PID': (272.2704, 194.0535, 61.4419), 'FOPID': (272.4219, 183.4217, 61.7051),
                   'PTID': (269.7661, 191.3410, 57.8277), 'FOPTID': (272.2918, 183.0013, 59.5320)},
    'disturbance': {'PID': (173.1580, 328.8085, 48.0855), 'FOPID': (154.1611, 267.0632, 39.8093),
                    'PTID': (158.5644, 245.4667, 36.7112), 'FOPTID': (157.0675, 241.7147, 35.8962)},
    'friction': {'PID': (110.4676, 184.6817, 68.1430), 'FOPID': (122.6951, 141.4255, 99.2728),
                 'PTID': (124.7802, 143.2402, 74.6087), 'FOPTID': (134.4499, 141.6841, 93.4725)},
}
#: Sec. 5.4: MAE reductions under friction quoted for PTID (joints 1 and 3, vs PID, FOPID and
#: FOPTID) and for FOPID (joint 2), percent.
PAPER_FRICTION_MAE_REDUCTION = {0: 20.2, 2: 44.5}
PAPER_FRICTION_J2_FOPID_REDUCTION = 12.1
#: Abstract: total energy of FOPTID lower by this many percent "as compared to others".
PAPER_ENERGY_REDUCTION = 2.45
#: The paper's wording of each claim tested (verbatim; the test finds each in the paper's text).
PAPER_QUOTES = {
    'C1': ('Sec. 5.1, Fig. 10', 'the proposed FOPTID approach tuned by GWO–PSO has the smallest '
                                'J_{ITAE} value'),
    'C2': ('Sec. 5.2, Fig. 13; Conclusions', 'the TID-based controllers produce smaller MAE error values '
                                             'as compared to others'),
    'C3': ('Sec. 5.2, Fig. 13; Conclusions', 'compared to the controllers (PID and PTID or FOPID and FOPTID), '
                                             'the TID-based controllers need lesser applied torque for '
                                             'tracking the desired joint trajectories than the PID-based '
                                             'controllers'),
    'C4': ('Sec. 5.3, Fig. 14', 'the TID-based controllers produce a smaller tracking error in each joint '
                                'than the other controllers'),
    'C5': ('Sec. 5.3; Conclusions', 'the proposed FOPTID controller was more capable of dealing with the '
                                    'disturbance in all joints during the reference trajectory tracking as '
                                    'compared to the PID, FOPID and PTID controllers'),
    'C6': ('Sec. 5.4, Fig. 16', 'a remarkable performance is achieved by the TID-based controllers for a '
                                'set point tracking task, in spite of added friction'),
    'C7': ('Sec. 5.4, Fig. 16', 'the PTID control strategy has good evaluation indicators with a smaller '
                                'value of the J_{ITAE}'),
    'C8': ('Sec. 5.4, Fig. 16', 'compared with the PID, FOPID and FOPTID controller, the MAE values are '
                                'reduced by 20.2% and 44.5% for joints 1 and 3, respectively'),
    'C8.2': ('Sec. 5.4, Fig. 16', 'As for joint 2, the FOPID controller can decrease the MAE values by 12.1%'),
    'C9': ('Table 3 (end of Sec. 5.4)', 'the minimum RMS values are achieved by the FOPTID controller for all the '
                                'two kinds of perturbations in the tests'),
    'C11': ('Abstract', 'increased robustness against various trajectories, external disturbances, and '
                        'joint frictions as compared to other controllers'),
    'C10': ('Abstract', 'the total energy consumption of the proposed controller for all joints has been '
                        'remarkably reduced by 2.45% as compared to others'),
}

MARGINS_TEXT = ('Time domain: the largest actuation delay d <= 20 samples (1 ms each) for which every '
                'delay 0..d stays stable with J_ITAE within 2x of d = 0 (fo_tuner.margins.time_delay_margin). '
                'Frequency domain, per joint: gain margin, phase margin, crossover and delay margin PM / wc '
                'of the loop of the controller\'s exact discrete transfer function with the joint\'s '
                'linearised plant, worst over points of the path (python-control; '
                'fo_tuner.margins.frequency_margins). "agree": the two delay margins within one sample.')
ROBUST_TEXT = ('Nominal = the paper\'s protocol (J_ITAE on the nominal plant). Robust = fo-tune --robust: '
               'the same optimiser and budget, minimising the cost over the scenario set below '
               '(actuation delay x inertia scale x friction). Both protocols\' best gains run the same '
               'tests (robust: fast engine only) and every scenario of the set.')
MC_TEXT = ('Each type\'s nominal and robust best on the figure-eight, on plants sampled with a seeded '
           'sampler (fo_tuner.montecarlo): link masses and inertias +-20 % per link, friction 0-2x Table 2, '
           'payload 0-2.5 kg at the wrist, actuation delay 0-2 samples. Success = no divergence. Boxes over '
           'the successful samples; claim C11 ranks a diverged plant last.')
ALPHA = 0.05  # significance level of the claim tests
#: Verdicts: the claimed direction significant / neither direction significant / the opposite
#: direction significant / the test's episodes diverge (no tracking to compare).
VERDICTS = ('confirmed', 'not confirmed', 'refuted', 'not testable')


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


def _test_label(data, test):
    if test == 'disturbance':
        return 'as printed'
    if test == 'disturbance_scaled':
        sc = data.get('settings', {}).get('disturbance_scale')
        return 'at %s of the rated torque' % ('%g %%' % (100 * float(sc)) if sc is not None else 'a fraction')
    return 'in the %s test' % test


def _runs(data, test, ctype, key, joint=None):
    """Per-run values of ``key`` (summed over joints unless ``joint``), diverged flags and
    divergence times (s or None) of a type's runs in ``test``."""
    if test == 'tuning_cost':     # the tuning's own costs (penalty when diverged)
        from .metrics import PENALTY_BASE
        runs = data['types'].get(ctype, {}).get('runs', [])
        v = np.array([float(r['cost']) for r in runs], float)
        return v, v >= PENALTY_BASE, [None] * v.size
    vals, div, at = [], [], []
    for m in data.get('per_run', {}).get(test, {}).get(ctype, []):
        v = m.get(key)
        if v is None:
            x = float('nan')
        else:
            x = float(v[joint]) if joint is not None else float(v if np.ndim(v) == 0 else np.sum(v))
        vals.append(x)
        div.append(bool(m.get('diverged', False)) or not math.isfinite(x))
        at.append(m.get('diverged_at'))
    return np.asarray(vals, float), np.asarray(div, bool), at


def _best_diverged(data, test, ctype):
    """(diverged, t) of the best gains' episode of ``ctype`` in ``test`` (the report's figures)."""
    m = data.get('tests', {}).get(test, {}).get(ctype, {}).get('metrics', {})
    return bool(m.get('diverged', False)), m.get('diverged_at')


def _ts(ts):
    ts = [t for t in ts if t is not None]
    if not ts:
        return ''
    lo, hi = min(ts), max(ts)
    return ' at t = %.3f s' % lo if abs(hi - lo) < 5e-4 else ' at t = %.3f-%.3f s' % (lo, hi)


def compare(data, test, a_types, b_types, key, joint=None):
    """One-sided rank-sum test of "the runs of ``a_types`` have smaller ``key`` than those of
    ``b_types``" (pooled over the types of each side) in ``test``.

    Divergence: a run that diverged ranks behind every completed run (its value is +inf: a
    diverged episode tracks worse than any that completes; penalty values are never compared).
    The comparison is *not testable* when the best gains of a compared type diverge in this test
    (the episode the paper's figures show) or when half or more of a type's runs diverge (its
    median is a divergence).  Returns a dict with ``testable``, ``U``, ``p`` (a < b), ``p_rev``
    (b < a), ``p_ab`` (P(a < b), the common-language effect size), the medians over completed
    runs, ``reduction_percent`` = 100 (1 - med_a / med_b) and the divergence notes."""
    out = {'a': list(a_types), 'b': list(b_types), 'test': test, 'key': key, 'joint': joint}
    A, B, notes, untestable = [], [], [], []
    meds = {}
    div = {}
    for side, types in (('a', a_types), ('b', b_types)):
        for c in types:
            v, d, at = _runs(data, test, c, key, joint)
            if v.size == 0:
                out.update(testable=False, reason='no runs of %s in the %s test' % (c, test), div={})
                return out
            bd, bt = (False, None) if test == 'tuning_cost' else _best_diverged(data, test, c)
            times = [t for t, x in zip(at, d) if x]
            div[c] = {'best': bd, 'best_t': bt, 'n_div': int(d.sum()), 'n': int(d.size), 'times': times}
            if bd:
                untestable.append('best %s diverges%s' % (c, _ts([bt])))
            if d.sum() * 2 >= d.size and d.any():
                untestable.append('%s: %d/%d runs diverge%s' % (c, d.sum(), d.size, _ts(times)))
            elif d.any():
                notes.append('%s: %d/%d runs diverge%s (ranked last)' % (c, d.sum(), d.size, _ts(times)))
            w = np.where(d, np.inf, v)
            (A if side == 'a' else B).append(w)
            meds[c] = float(np.median(v[~d])) if (~d).any() else float('nan')
    out['div'] = div
    a = np.concatenate(A)
    b = np.concatenate(B)
    out['n'] = (int(a.size), int(b.size))
    out['median'] = meds
    out['notes'] = notes
    ma = float(np.median(a[np.isfinite(a)])) if np.isfinite(a).any() else float('nan')
    mb = float(np.median(b[np.isfinite(b)])) if np.isfinite(b).any() else float('nan')
    out['median_a'], out['median_b'] = ma, mb
    out['reduction_percent'] = 100.0 * (1.0 - ma / mb) if mb > 0 and math.isfinite(ma) else float('nan')
    if untestable:
        out.update(testable=False, reason='; '.join(dict.fromkeys(untestable)))
        return out
    # +inf ranks behind everything; a finite stand-in keeps scipy's arithmetic finite
    fin = np.concatenate([a, b])
    big = (np.max(np.abs(fin[np.isfinite(fin)])) if np.isfinite(fin).any() else 1.0) * 10.0 + 1.0
    a = np.where(np.isfinite(a), a, big)
    b = np.where(np.isfinite(b), b, big)
    u, p = ranksum_less(a, b)
    _, p_rev = ranksum_less(b, a)
    out.update(testable=True, U=u, p=p, p_rev=p_rev,
               p_ab=(1.0 - u / (a.size * b.size)) if math.isfinite(u) else 0.5)
    return out


def _cmp_text(r, unit=''):
    la = '+'.join(r['a'])
    lb = '+'.join(r['b'])
    if not r.get('testable'):
        return '%s vs %s: %s' % (la, lb, r.get('reason', 'not testable'))
    if not math.isfinite(r['U']):
        return '%s vs %s: median %s vs %s%s (%d + %d runs), all values equal: no difference' % (
            la, lb, _fmt(r['median_a'], 5), _fmt(r['median_b'], 5), unit, r['n'][0], r['n'][1])
    s = ('%s vs %s: median %s vs %s%s (%d + %d runs), U = %g, p = %.3g, P(%s < %s) = %.2f, '
         'reduction %.1f %%' % (la, lb, _fmt(r['median_a'], 5), _fmt(r['median_b'], 5), unit, r['n'][0],
                                r['n'][1], r['U'], r['p'], la, lb, r['p_ab'], r['reduction_percent']))
    if r.get('notes'):
        s += ' [' + '; '.join(r['notes']) + ']'
    return s


def _verdict(results):
    """All comparisons must hold: not testable if any is; confirmed if all are significant;
    refuted if any is significant the other way; else not confirmed."""
    if any(not r.get('testable') for r in results):
        return 'not testable'
    if all(r['p'] < ALPHA for r in results):
        return 'confirmed'
    if any(r['p_rev'] < ALPHA for r in results):
        return 'refuted'
    return 'not confirmed'


def _not_testable_text(results, what):
    """'not testable as printed: best PID, PTID, FOPTID diverge at t = 2.004-2.011 s; ...'."""
    div = {}
    for r in results:
        div.update(r.get('div', {}))
    order = [c for c in CONTROLLER_ORDER if c in div] + [c for c in div if c not in CONTROLLER_ORDER]
    best = [c for c in order if div[c]['best']]
    most = [c for c in order if not div[c]['best'] and div[c]['n_div'] * 2 >= div[c]['n'] > 0]
    parts = []
    if best:
        parts.append('best %s diverge%s%s' % (', '.join(best), '' if len(best) > 1 else 's',
                                             _ts([div[c]['best_t'] for c in best])))
    for c in most:
        parts.append('%d/%d runs of %s diverge%s' % (div[c]['n_div'], div[c]['n'], c, _ts(div[c]['times'])))
    other = [r.get('reason') for r in results if not r.get('testable') and not r.get('div')]
    parts += [o for o in other if o]
    label = next((r.get('label') for r in results if not r.get('testable') and r.get('label')), '')
    runs = ', '.join('%s %d/%d' % (c, div[c]['n_div'], div[c]['n']) for c in order)
    cmp_ = '; '.join('+'.join(r['a']) + ' vs ' + '+'.join(r['b']) for r in results)
    return 'not testable%s: %s (runs diverged: %s; compared %s, %s)' % (
        (' ' + label) if label else '', '; '.join(parts), runs, cmp_, what)


def _claim(cid, claim, results, what, unit='', extra='', quote_id=None):
    verdict = _verdict(results)
    src, quote = PAPER_QUOTES.get(quote_id or cid.rstrip('s').split('.')[0], ('', ''))
    ev = what + ': ' + '; '.join(_cmp_text(r, unit) for r in results)
    if verdict == 'not testable':
        ev = _not_testable_text(results, what)
    if extra:
        ev += '. ' + extra
    return {'id': cid, 'source': src, 'quote': quote, 'claim': claim, 'verdict': verdict,
            'confirmed': verdict == 'confirmed', 'evidence': ev, 'comparisons': results,
            'p': {('+'.join(r['a']) + '<' + '+'.join(r['b'])): r.get('p') for r in results}}


def _cmps(data, test, pairs, key, joint=None):
    out = []
    for a, b in pairs:
        r = compare(data, test, a, b, key, joint)
        r['label'] = _test_label(data, test)
        out.append(r)
    return out


def _have(data, test):
    return test in data.get('per_run', {}) and data['per_run'][test]


def _paper_table3_check(test):
    T = PAPER_TABLE3_RMS[test]
    tot = {c: sum(v) for c, v in T.items()}
    best = min(tot, key=tot.get)
    per_joint = [min(T, key=lambda c: T[c][j]) for j in range(3)]
    return ('In the paper\'s own Table 3 (%s) the sum over joints is smallest for %s (%s) and the per-joint '
            'minima are %s' % (test, best, ', '.join('%s %.4f' % (c, tot[c]) for c in CONTROLLER_ORDER),
                               ', '.join('joint %d %s' % (j + 1, c) for j, c in enumerate(per_joint))))


def evaluate_claims(data) -> List[Dict]:
    """The paper's claims (:data:`PAPER_QUOTES`), each tested on our runs with one-sided rank-sum
    tests (:func:`compare`); verdicts :data:`VERDICTS`."""
    claims = []
    types = _types(data)
    tid = [c for c in TID_BASED if c in types]
    pidb = [c for c in PID_BASED if c in types]
    others = lambda x: [c for c in types if c != x]  # noqa: E731

    def each(x):
        return [([x], [c]) for c in others(x)]

    if 'FOPTID' in types and len(types) > 1:
        rs = _cmps(data, 'tuning_cost', each('FOPTID'), None)
        costs = {c: np.array([r['cost'] for r in data['types'][c]['runs']], float) for c in types}
        best_type = min(types, key=lambda c: np.min(costs[c]))
        claims.append(_claim('C1', 'FOPTID has the lowest J_ITAE after tuning.', rs,
                             'J_ITAE of each run\'s best candidate (the tuning cost)',
                             extra='lowest single run: %s' % best_type))
    if tid and pidb:
        if _have(data, 'trajectory'):
            claims.append(_claim('C2', 'TID-based controllers (PTID, FOPTID) track the different '
                                       'trajectory (figure-eight) better than PID-based ones (PID, FOPID).',
                                 _cmps(data, 'trajectory', [(tid, pidb)], 'mae'),
                                 'sum over joints of MAE (rad) on the figure-eight'))
            pairs = [(['PTID'], ['PID']), (['FOPTID'], ['FOPID'])]
            pairs = [p for p in pairs if p[0][0] in types and p[1][0] in types]
            claims.append(_claim('C3', 'TID-based controllers need less torque (RMS) than their PID-based '
                                       'counterparts on the different trajectory (PTID < PID, FOPTID < FOPID).',
                                 _cmps(data, 'trajectory', pairs, 'rms'),
                                 'sum over joints of RMS torque (N m) on the figure-eight'))
        for test, suf in (('disturbance', ''), ('disturbance_scaled', 's')):
            if _have(data, test):
                claims.append(_claim('C4' + suf, 'TID-based controllers track better than PID-based ones '
                                                 'under the Eq. 31 disturbance (%s).' % _test_label(data, test),
                                     _cmps(data, test, [(tid, pidb)], 'mae'),
                                     'sum over joints of MAE (rad)'))
    for test, suf in (('disturbance', ''), ('disturbance_scaled', 's')):
        if 'FOPTID' in types and len(types) > 1 and _have(data, test):
            claims.append(_claim('C5' + suf, 'FOPTID rejects the Eq. 31 disturbance (%s) better than each of '
                                             'PID, FOPID and PTID.' % _test_label(data, test),
                                 _cmps(data, test, each('FOPTID'), 'mae'), 'sum over joints of MAE (rad)'))
    if _have(data, 'friction'):
        if tid and pidb:
            claims.append(_claim('C6', 'TID-based controllers track better than PID-based ones under '
                                       'Table 2 friction.', _cmps(data, 'friction', [(tid, pidb)], 'itae'),
                                 'J_ITAE under friction'))
        if 'PTID' in types and len(types) > 1:
            claims.append(_claim('C7', 'PTID has the smallest J_ITAE under friction.',
                                 _cmps(data, 'friction', each('PTID'), 'itae'), 'J_ITAE under friction'))
            for j, quoted in PAPER_FRICTION_MAE_REDUCTION.items():
                rs = _cmps(data, 'friction', each('PTID'), 'mae', joint=j)
                c = _claim('C8.%d' % (j + 1), 'Under friction, PTID lowers the MAE of joint %d compared with '
                                              'each of the others (paper: by %.1f %%).' % (j + 1, quoted),
                           rs, 'MAE of joint %d (rad)' % (j + 1), quote_id='C8')
                c['reduction_percent'] = min((r['reduction_percent'] for r in rs), default=float('nan'))
                claims.append(c)
        if 'FOPID' in types and len(types) > 1:
            rs = _cmps(data, 'friction', each('FOPID'), 'mae', joint=1)
            c = _claim('C8.2', 'Under friction, FOPID lowers the MAE of joint 2 compared with each of the '
                               'others (paper: by %.1f %%).' % PAPER_FRICTION_J2_FOPID_REDUCTION,
                       rs, 'MAE of joint 2 (rad)', quote_id='C8.2')
            c['reduction_percent'] = min((r['reduction_percent'] for r in rs), default=float('nan'))
            claims.append(c)
    if 'FOPTID' in types and len(types) > 1:
        for test, cid in (('trajectory', 'C9a'), ('disturbance', 'C9b'), ('disturbance_scaled', 'C9bs')):
            if _have(data, test):
                claims.append(_claim(cid, 'FOPTID needs the smallest RMS torque (Table 3) %s.' % (
                    'on the different trajectory' if test == 'trajectory' else
                    'under the Eq. 31 disturbance (%s)' % _test_label(data, test)),
                    _cmps(data, test, each('FOPTID'), 'rms'), 'sum over joints of RMS torque (N m)',
                    extra=_paper_table3_check('trajectory' if test == 'trajectory' else 'disturbance'),
                    quote_id='C9'))
        if _have(data, 'trajectory'):
            T = PAPER_TABLE3_RMS['trajectory']
            red = {c: 100.0 * (1.0 - sum(T['FOPTID']) / sum(T[c])) for c in others('FOPTID') if c in T}
            extra = ('"energy" is not defined in the paper; the printed %.2f %% is 1 - sum_j RMS_FOPTID / '
                     'sum_j RMS_PID of its Table 3, different trajectory (%s), the only reading we found that '
                     'gives it, so energy here = sum over joints of RMS torque on the figure-eight' % (
                         PAPER_ENERGY_REDUCTION,
                         ', '.join('vs %s %.3f %%' % (c, v) for c, v in red.items())))
            ee = [compare(data, 'trajectory', ['FOPTID'], [c], 'energy_abs') for c in others('FOPTID')]
            if all(r.get('testable') for r in ee):
                extra += ('; the mechanical energy integral of sum_j |u_j dq_j| dt (J), median FOPTID %s vs %s' % (
                    _fmt(ee[0]['median_a']), ', '.join('%s %s' % (r['b'][0], _fmt(r['median_b'])) for r in ee)))
            claims.append(_claim('C10', 'FOPTID\'s total energy over all joints is lower than the others\' '
                                        '(paper: by %.2f %%).' % PAPER_ENERGY_REDUCTION,
                                 _cmps(data, 'trajectory', each('FOPTID'), 'rms'),
                                 'sum over joints of RMS torque (N m) on the figure-eight', extra=extra))
    claims += montecarlo_claims(data)
    return claims


def montecarlo_claims(data) -> List[Dict]:
    """C11: "FOPTID is more robust than PID" on the Monte Carlo plants (nominal and robust
    best): one-sided rank-sum over the sampled plants, a diverged plant ranked last
    (fo_tuner.montecarlo.compare), with the success rates (Fisher) beside it."""
    if not _mc_ok(data):
        return []
    out = []
    mc = data['montecarlo']
    src, quote = PAPER_QUOTES['C11']
    for proto, cmp_ in (mc.get('compare') or {}).items():
        ab, ba = cmp_['itae']['ab'], cmp_['itae']['ba']
        mab = cmp_.get('mae', {}).get('ab')
        if ab['confirmed']:
            verdict = 'confirmed'
        elif ba['p_ranksum'] < ALPHA:
            verdict = 'refuted'
        else:
            verdict = 'not confirmed'
        ev = ('%d sampled plants, figure-eight: success FOPTID %.1f %% vs PID %.1f %% (Fisher one-sided p = %.3g); '
              'J_ITAE per plant (diverged = last) median %s vs %s, rank-sum p = %.3g (reverse p = %.3g), '
              'paired signed-rank p = %.3g' % (
                  ab['n'], 100 * ab['success_a'], 100 * ab['success_b'], ab['p_success'],
                  _fmt(ab['median_a']) if not isinstance(ab['median_a'], str) else ab['median_a'],
                  _fmt(ab['median_b']) if not isinstance(ab['median_b'], str) else ab['median_b'],
                  ab['p_ranksum'], ba['p_ranksum'], ab['p_signed_rank']))
        if mab:
            ev += '; MAE (mean over joints) rank-sum p = %.3g' % mab['p_ranksum']
        cid = 'C11' if proto == 'nominal' else 'C11r'
        out.append({'id': cid, 'source': src + ' (tested as issue #10.4 asks)', 'quote': quote,
                    'claim': 'FOPTID is more robust than PID on sampled plants (%s protocol\'s best gains).' % proto,
                    'verdict': verdict, 'confirmed': verdict == 'confirmed', 'evidence': ev,
                    'comparisons': [ab, ba], 'p': {'FOPTID<PID': ab['p_ranksum']}})
    return out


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
    """RMS control torque per robustness test and joint, ours beside the paper's (the paper has no
    column for the scaled disturbance: '-')."""
    header = ['test', 'joint'] + [x for c in _types(data) for x in (c, c + ' paper')]
    rows = []
    for test in ('trajectory', 'disturbance', 'disturbance_scaled', 'friction'):
        if test not in data.get('tests', {}):
            continue
        for j in range(3):
            row = [test, j + 1]
            for c in _types(data):
                paper = PAPER_TABLE3_RMS.get(test, {}).get(c)
                row += [data['tests'][test][c]['metrics']['rms'][j], paper[j] if paper else None]
            rows.append(row)
    return header, rows


def _div_text(m):
    if not m.get('diverged', False):
        return 'no'
    t = m.get('diverged_at')
    return 'at %.3f s' % t if t is not None else 'yes'


def table_disturbance(data):
    """The disturbance test as printed and at the resistible scale, side by side (best gains)."""
    header = ['controller']
    tests = [t for t in ('disturbance', 'disturbance_scaled') if t in data.get('tests', {})]
    for t in tests:
        lab = 'printed' if t == 'disturbance' else 'scaled'
        header += ['%s: diverged' % lab, '%s: J_ITAE' % lab] + ['%s: MAE%d (rad)' % (lab, j + 1) for j in range(3)] \
            + ['%s: RMS sum (N m)' % lab, '%s: runs diverged' % lab]
    rows = []
    if len(tests) < 1:
        return header, rows
    for c in _types(data):
        row = [c]
        for t in tests:
            m = data['tests'][t][c]['metrics']
            runs = data.get('per_run', {}).get(t, {}).get(c, [])
            nd = sum(1 for r in runs if r.get('diverged'))
            row += [_div_text(m), m['itae']] + list(m['mae']) + [float(np.sum(m['rms'])),
                                                                  '%d/%d' % (nd, len(runs))]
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
                        + [_div_text(m)])
    return header, rows


def _scenario_label(sc) -> str:
    parts = ['d=%d' % int(sc.get('delay', 0)), 'J x%g' % float(sc.get('inertia_scale', 1.0)),
             'friction' if sc.get('friction') else 'no friction']
    if sc.get('payload'):
        parts.append('+%g kg' % float(sc['payload']))
    if sc.get('armature') is not None:
        parts.append('armature')
    return ', '.join(parts)


def _num(v):
    """A margin value as stored (float, or 'inf' for an infinite gain margin)."""
    if isinstance(v, str):
        return v
    return None if v is None else float(v)


def table_margins(data):
    """Per protocol and type: the time-domain delay margin (largest d <= 20 samples with ITAE
    within 2x of d = 0) and, per joint, GM / PM / crossover / delay margin of the linearised loop."""
    header = ['protocol', 'controller', 'delay margin, time domain (samples)', '(ms)',
              'delay margin, linearised 3-joint loop, finite horizon (samples; compared)',
              'agree (1 sample)', 'strict: every frozen path point stable (samples)']
    for j in range(3):
        header += ['j%d GM (dB)' % (j + 1), 'j%d PM (deg)' % (j + 1), 'j%d wc (rad/s)' % (j + 1),
                   'j%d DM (ms)' % (j + 1)]
    rows = []
    for proto in ('nominal', 'robust'):
        for c in CONTROLLER_ORDER:
            m = (data.get('margins') or {}).get(proto, {}).get(c)
            if not m:
                continue
            if 'error' in m:
                rows.append([proto, c, m['error']] + [None] * (len(header) - 3))
                continue
            td, fd = m.get('time', {}), m.get('frequency', {})
            row = [proto, c, td.get('delay_margin'), td.get('delay_margin_ms'),
                   fd.get('delay_margin_samples_horizon'), 'yes' if m.get('agree') else 'no',
                   fd.get('delay_margin_samples')]
            joints = fd.get('joints') or [{}] * 3
            for jm in joints[:3]:
                row += [_num(jm.get('gain_margin_db')), _num(jm.get('phase_margin_deg')),
                        _num(jm.get('crossover_rad_s')), _num(jm.get('delay_margin_ms'))]
            rows.append(row)
    return header, rows


def _proto_metrics(data, proto, test, c):
    src = data if proto == 'nominal' else (data.get('robust') or {})
    return (src.get('tests') or {}).get(test, {}).get(c, {}).get('metrics')


def table_protocols(data):
    """The paper's (nominal) protocol beside the robust one, per type: costs, MAE, margins."""
    header = ['controller', 'protocol', 'J_ITAE tuning path (nominal plant)', 'robust cost (%s over '
              'scenarios)' % (data.get('scenarios') or {}).get('stat', 'mean'), 'scenarios diverged',
              'MAE1 (rad)', 'MAE2 (rad)', 'MAE3 (rad)', 'figure-eight MAE sum (rad)',
              'figure-eight RMS sum (N m)', 'scaled disturbance MAE sum (rad)', 'delay margin (samples)']
    rows = []
    if not data.get('robust'):
        return header, rows
    for c in CONTROLLER_ORDER:
        for proto in ('nominal', 'robust'):
            tun = _proto_metrics(data, proto, 'tuning', c)
            if tun is None:
                continue
            sc = ((data.get('scenarios') or {}).get('types', {}).get(c) or {}).get(proto) or {}
            per = sc.get('per_scenario') or []
            tr = _proto_metrics(data, proto, 'trajectory', c) or {}
            ds = _proto_metrics(data, proto, 'disturbance_scaled', c) or {}
            m = ((data.get('margins') or {}).get(proto) or {}).get(c) or {}
            rows.append([c, proto, tun['itae'] if not tun.get('diverged') else None, sc.get('robust_cost'),
                         '%d/%d' % (sum(1 for p in per if p.get('diverged')), len(per)) if per else '-']
                        + list(tun['mae'])
                        + [float(np.sum(tr['mae'])) if tr else None, float(np.sum(tr['rms'])) if tr else None,
                           float(np.sum(ds['mae'])) if ds and not ds.get('diverged') else None,
                           (m.get('time') or {}).get('delay_margin')])
    return header, rows


def table_scenarios(data):
    """The robust scenario set: cost of each type's nominal and robust best per scenario."""
    sc = data.get('scenarios') or {}
    types = [c for c in CONTROLLER_ORDER if c in sc.get('types', {})]
    header = ['scenario'] + ['%s %s' % (c, p) for c in types for p in ('nominal', 'robust')]
    rows = []
    for i, s in enumerate(sc.get('scenarios') or []):
        row = [_scenario_label(s)]
        for c in types:
            for p in ('nominal', 'robust'):
                per = (sc['types'][c].get(p) or {}).get('per_scenario') or []
                if i < len(per):
                    row.append('diverged' if per[i]['diverged'] else per[i]['cost'])
                else:
                    row.append(None)
        rows.append(row)
    return header, rows


def _mc_ok(data):
    mc = data.get('montecarlo') or {}
    return bool(mc.get('labels')) and 'error' not in mc


def table_montecarlo(data):
    """Monte Carlo: per controller (type and protocol), success rate and ITAE / MAE quantiles over
    the successful samples."""
    header = ['controller', 'plants', 'success rate', 'diverged', 'ITAE q5', 'ITAE median', 'ITAE q95',
              'MAE median (deg, per joint)', 'MAE q95 (deg, per joint)']
    rows = []
    if not _mc_ok(data):
        return header, rows
    for lab, rec in data['montecarlo']['summary'].items():
        it = rec.get('itae') or {}
        md = rec.get('mae_deg') or {}
        rows.append([lab, rec['n'], '%.1f %%' % (100 * rec['success_rate']), rec['n_diverged'],
                     it.get('q5'), it.get('q50'), it.get('q95'),
                     ' / '.join('%.3g' % v for v in md['q50']) if md else '-',
                     ' / '.join('%.3g' % v for v in md['q95']) if md else '-'])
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


def _dist_title(data, test):
    if test == 'disturbance':
        return 'Eq. 31 as printed (peaks 500 / 700 / 900 N m)'
    pk = data.get('settings', {}).get('disturbance_peak')
    sc = data.get('settings', {}).get('disturbance_scale')
    return 'Eq. 31 shape, peaks %s of rated%s' % ('%g %%' % (100 * float(sc)) if sc else 'a fraction',
                                                 ' (%s N m)' % ' / '.join('%g' % v for v in pk) if pk else '')


def fig_disturbance_compare(data, path):
    """Tracking error under Eq. 31 as printed (left) and at the resistible scale (right), best gains;
    a cross marks where an episode diverged (it has no samples after that)."""
    plt = _plt()
    tests = [t for t in ('disturbance', 'disturbance_scaled') if t in data.get('tests', {})]
    fig, axes = plt.subplots(3, len(tests), figsize=(6 * len(tests), 8), squeeze=False, sharex=True)
    for k, test in enumerate(tests):
        for c, s in _series(data, test).items():
            t = np.asarray(s['t'])
            err = np.degrees(np.asarray(s['q_ref']) - np.asarray(s['q']))
            m = data['tests'][test][c]['metrics']
            for j in range(3):
                axes[j, k].plot(t, err[:, j], color=COLOURS[c], lw=1, label=c)
                if m.get('diverged'):
                    ok = np.isfinite(err[:, j])
                    if ok.any():
                        i = np.flatnonzero(ok)[-1]
                        axes[j, k].plot(t[i], err[i, j], 'x', color=COLOURS[c], ms=9, mew=2)
        for j in range(3):
            axes[j, k].set_ylabel('e%d (deg)' % (j + 1))
            axes[j, k].grid(True, alpha=0.3)
            if test == 'disturbance':
                axes[j, k].set_yscale('symlog', linthresh=1.0)
        axes[0, k].set_title(_dist_title(data, test))
        axes[2, k].set_xlabel('time (s)')
    axes[0, 0].legend(fontsize=8)
    _finish(plt, fig, path, 'Disturbance rejection: Eq. 31 as printed vs at a resistible scale '
                            '(x: episode diverged)', dpi=100)


def fig_scenarios(data, path):
    """Cost of the nominal and the robust best of each type in each scenario of the robust set
    (log scale; a diverged episode is drawn as a hatched bar at the top)."""
    plt = _plt()
    sc = data.get('scenarios') or {}
    types = [c for c in CONTROLLER_ORDER if c in sc.get('types', {})]
    labels = [_scenario_label(s) for s in sc.get('scenarios') or []]
    fig, axes = plt.subplots(1, max(len(types), 1), figsize=(4.2 * max(len(types), 1), 4.8), squeeze=False,
                             sharey=True)
    x = np.arange(len(labels))
    fin = [p['cost'] for c in types for q in ('nominal', 'robust')
           for p in ((sc['types'][c].get(q) or {}).get('per_scenario') or []) if not p['diverged']]
    top = (max(fin) * 3.0) if fin else 10.0
    for k, c in enumerate(types):
        ax = axes[0, k]
        for i, (q, alpha) in enumerate((('nominal', 0.45), ('robust', 1.0))):
            per = (sc['types'][c].get(q) or {}).get('per_scenario') or []
            h = [top if p['diverged'] else p['cost'] for p in per]
            bars = ax.bar(x[:len(h)] + (i - 0.5) * 0.4, h, 0.4, color=COLOURS[c], alpha=alpha,
                          label='%s best' % q)
            for b, p in zip(bars, per):
                if p['diverged']:
                    b.set_hatch('xx')
        ax.set_yscale('log')
        ax.set_xticks(x, labels, rotation=70, fontsize=7)
        ax.set_title(c)
        ax.grid(True, axis='y', alpha=0.3)
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel('J_ITAE in the scenario (hatched: diverged)')
    _finish(plt, fig, path, 'Robust scenario set: nominal-protocol vs robust-protocol best gains', dpi=100)


def fig_montecarlo(data, path):
    """Box plots of ITAE and mean-over-joints MAE over the successful sampled plants, per type and
    protocol; the success rate under each box."""
    plt = _plt()
    mc = data['montecarlo']
    labels = list(mc['labels'])
    itae = np.asarray(mc['itae'], float)
    mae = np.degrees(np.asarray(mc['mae'], float).mean(axis=-1))
    div = np.asarray(mc['diverged'], bool)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    for ax, vals, ylab, logy in ((axes[0], itae, 'J_ITAE on the figure-eight (rad s^2)', True),
                                 (axes[1], mae, 'MAE, mean over joints (deg)', True)):
        series = [v[~d] if (~d).any() else np.array([np.nan]) for v, d in zip(vals, div)]
        bp = ax.boxplot(series, patch_artist=True, showfliers=True, widths=0.6)
        for k, (b, lab) in enumerate(zip(bp['boxes'], labels)):
            c = mc['ctypes'][k]
            b.set_facecolor(COLOURS.get(c, '#888'))
            b.set_alpha(1.0 if lab.endswith('robust') else 0.45)
        ax.set_xticks(np.arange(1, len(labels) + 1),
                      ['%s\n%.1f %% ok' % (lab.replace(' ', '\n'), 100 * (1 - d.mean())) for lab, d in zip(labels, div)],
                      fontsize=7)
        if logy:
            ax.set_yscale('log')
        ax.set_ylabel(ylab)
        ax.grid(True, axis='y', alpha=0.3)
    _finish(plt, fig, path, 'Monte Carlo: %d sampled plants (masses, inertias +-20 %%, friction 0-2x, payload '
                            '0-2.5 kg, delay 0-2 samples); successful samples only' % int(mc['n']), dpi=100)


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


def _episode_length(data):
    """Episode length (s) and how it was set: the settings' duration, else the series' own length."""
    s = data.get('settings', {})
    if s.get('duration') is not None:
        return float(s['duration']), 'as set'
    for per in data.get('tests', {}).values():
        for v in per.values():
            t = (v.get('series') or {}).get('t')
            if t is not None and len(t) > 1:
                t = np.asarray(t, float)
                # a diverged episode's series is shorter: take the longest
                n = max(len((w.get('series') or {}).get('t', ())) for w in per.values())
                return float(n * (t[1] - t[0])), 'the trajectories\' own length'
    return None, ''


def _claim_line(c):
    return '%s %s' % (c['id'], c['verdict'].upper())


def build_report(data, out_dir) -> Dict[str, object]:
    """Write the report into ``out_dir``; returns {'figures': [...], 'tables': {...}, 'claims': [...]}.

    Optional sections, when ``data`` has them: ``extra_sections``: a list of ``(title, text,
    {table name: (header, rows)}, [(figure file, function(data, path))])`` (margins, robust
    tuning, Monte Carlo: see :mod:`fo_tuner.reproduce`)."""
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
    if any(_series(data, t) for t in ('disturbance', 'disturbance_scaled') if t in data.get('tests', {})):
        fig('disturbance_compare.png', fig_disturbance_compare, data)

    if (data.get('scenarios') or {}).get('types'):
        fig('scenarios.png', fig_scenarios, data)
    if _mc_ok(data):
        fig('montecarlo.png', fig_montecarlo, data)
    tables = {'table1': table1(data), 'itae': table_itae(data), 'table3': table3(data),
              'tests': table_tests(data), 'disturbance': table_disturbance(data),
              'margins': table_margins(data), 'protocols': table_protocols(data),
              'scenarios': table_scenarios(data), 'montecarlo': table_montecarlo(data)}
    extra = []
    for title, text, tabs, figs in data.get('extra_sections', []) or []:
        for name, tab in tabs.items():
            tables[name] = tab
        for fname, fn in figs:
            try:
                fig(fname, fn, data)
            except Exception as exc:  # a figure must not lose the report
                text = (text + ' ' if text else '') + '(figure %s failed: %s)' % (fname, exc)
        extra.append((title, text, [f for f, _ in figs], list(tabs)))
    for name, (h, rows) in tables.items():
        _write_csv(os.path.join(out_dir, 'tables', name + '.csv'), h, rows)
    claims = evaluate_claims(data) + list(data.get('extra_claims', []) or [])
    _write_csv(os.path.join(out_dir, 'tables', 'claims.csv'),
               ['id', 'verdict', 'claim', 'source', 'paper', 'evidence'],
               [[c['id'], c['verdict'], c['claim'], c.get('source', ''), c.get('quote', ''), c['evidence']]
                for c in claims])

    s = data.get('settings', {})
    dur, how = _episode_length(data)
    dur_txt = ('%g s, %s' % (dur, how)) if dur is not None else 'length not recorded'
    bags = s.get('bags')
    scale = s.get('disturbance_scale')
    intro = ('Reproduction of the paper\'s protocol on our RX-60 surrogate model: %s, %s runs x %s '
             'iterations x population %s per controller type, objective %s on the "%s" trajectory '
             '(%s), seed %s. Robustness tests run the best gains of each type%s. Absolute values differ '
             'from the paper (different dynamic model and reference paths); compare rankings and ratios.'
             % (s.get('optimizer', 'gwo-pso'), s.get('runs'), s.get('iterations'), s.get('population'),
                s.get('objective', 'itae'), s.get('trajectory', 'circle'), dur_txt, s.get('seed'),
                (' through the ROS 2 node graph in lockstep, each episode recorded as an MCAP bag in the '
                 'folder %s/' % str(bags).rstrip('/')) if bags else ''))
    if scale:
        intro += (' The disturbance test runs twice: Eq. 31 as printed (peaks 500 / 700 / 900 N m, 4x, 10x '
                  'and 24x the rated torques 126 / 71 / 38 N m) and with Eq. 31\'s shape scaled so that '
                  'each joint\'s peak is %g %% of its rated torque.' % (100 * float(scale)))
    verdict_note = ('Verdicts: CONFIRMED = the claimed direction is significant (one-sided Wilcoxon '
                    'rank-sum over the runs, alpha = %g); NOT CONFIRMED = no significant difference; '
                    'REFUTED = the opposite direction is significant; NOT TESTABLE = the compared '
                    'controllers diverge in the test (their best gains, or half their runs): a diverged '
                    'episode has no tracking to compare, and penalty values are never compared. A run '
                    'that diverged where most did not ranks last. P(a < b) is the common-language effect '
                    'size 1 - U / (n_a n_b); reductions are 1 - median_a / median_b over completed runs.'
                    % ALPHA)
    sections = [
        ('J_ITAE after tuning', ['itae_bars.png', 'convergence.png'], ['itae']),
        ('Table 1: best gains and MAE per joint (tuning trajectory)', [], ['table1']),
        ('Tracking on the tuning trajectory (cf. Fig. 11)', ['tracking_tuning.png', 'task_space_tuning.png'], []),
        ('Different trajectory (cf. Figs. 12, 13)', ['tracking_trajectory.png', 'task_space_trajectory.png'], []),
        ('Disturbance rejection (cf. Fig. 14): Eq. 31 as printed and at a resistible scale',
         ['disturbance_compare.png', 'tracking_disturbance.png', 'tracking_disturbance_scaled.png'],
         ['disturbance']),
        ('Friction (cf. Figs. 15, 16)', ['tracking_friction.png'], []),
        ('Control torques (cf. Fig. 17) and Table 3: RMS torque', ['torques.png'], ['table3']),
        ('All tests: J_ITAE, MAE and RMS of the best gains (a diverged episode\'s J_ITAE, MAE and RMS '
         'cover only the part before it left the speed bound; its cost is the penalty)', ['mae_rms.png'], ['tests']),
    ]
    sections = [(t, '', f, tb) for t, f, tb in sections]
    sections += [
        ('Stability margins of the best gains', MARGINS_TEXT, [], ['margins']),
        ('The paper\'s protocol beside the robust protocol', ROBUST_TEXT, ['scenarios.png'],
         ['protocols', 'scenarios']),
        ('Monte Carlo robustness', MC_TEXT if _mc_ok(data) else (
            'Monte Carlo not run: %s' % (data.get('montecarlo') or {}).get('error') if data.get('montecarlo') else ''),
         ['montecarlo.png'], ['montecarlo']),
    ] + extra
    md = ['# fo-ros reproduction report', '', intro, '']
    ht = ['<!doctype html><html><head><meta charset="utf-8"><title>fo-ros reproduction report</title>',
          '<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}'
          'table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #bbb;padding:2px 6px;'
          'text-align:right}th{background:#eee}img{max-width:100%;border:1px solid #ddd;margin:4px 0}'
          '.ok{color:#070}.no{color:#a00}.nt{color:#a60}</style></head><body>',
          '<h1>fo-ros reproduction report</h1>', '<p>%s</p>' % html.escape(intro)]
    md += ['## The paper\'s claims, tested on our runs', '', verdict_note, '']
    ht += ['<h2>The paper\'s claims, tested on our runs</h2>', '<p>%s</p>' % html.escape(verdict_note), '<ul>']
    cls = {'confirmed': 'ok', 'not confirmed': 'no', 'refuted': 'no', 'not testable': 'nt'}
    for c in claims:
        q = (' Paper (%s): "%s".' % (c['source'], c['quote'])) if c.get('quote') else ''
        md.append('- **%s** %s%s Our runs: %s.' % (_claim_line(c), c['claim'], q, c['evidence']))
        ht.append('<li><b class="%s">%s</b> %s%s Our runs: %s.</li>' % (
            cls.get(c['verdict'], 'no'), _claim_line(c), html.escape(c['claim']), html.escape(q),
            html.escape(c['evidence'])))
    ht.append('</ul>')
    md.append('')
    have = set(os.path.basename(f) for f in figures)
    for title, text, figs, tabs in sections:
        figs = [f for f in figs if f in have]
        tabs = [t for t in tabs if tables[t][1]]
        if not figs and not tabs and not text:
            continue
        md += ['## ' + title, '']
        ht.append('<h2>%s</h2>' % html.escape(title))
        if text:
            md += [text, '']
            ht.append('<p>%s</p>' % html.escape(text))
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

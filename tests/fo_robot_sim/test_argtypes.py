"""fo_robot_sim.argtypes: the console scripts' number and name checks."""
import argparse

import pytest

from fo_robot_sim import argtypes as at


@pytest.mark.parametrize('fn, good, bad', [
    (at.positive_int, [('1', 1), ('12', 12)], ['0', '-1', '1.5', 'x', '']),
    (at.nonneg_int, [('0', 0), ('7', 7)], ['-1', 'nan', '2.0', 'x']),
    (at.positive_float, [('0.002', 0.002), ('12', 12.0), ('1e3', 1e3)],
     ['0', '-1', 'nan', 'inf', '-inf', 'x']),
    (at.nonneg_float, [('0', 0.0), ('0.5', 0.5)], ['-0.1', 'nan', 'inf', 'x']),
    (at.port, [('0', 0), ('8765', 8765), ('65535', 65535)], ['-1', '65536', '99999', 'x']),
])
def test_accepts_what_it_should_and_refuses_the_rest(fn, good, bad):
    for text, value in good:
        v = fn(text)
        assert v == value and type(v) is type(value)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            fn(text)


def test_one_of_names_the_choices_and_works_as_an_argparse_type(capsys):
    ap = argparse.ArgumentParser(prog='x')
    ap.add_argument('--trajectory', type=at.one_of(('circle', 'figure_eight'), 'trajectory'))
    assert ap.parse_args(['--trajectory', 'figure_eight']).trajectory == 'figure_eight'
    with pytest.raises(SystemExit) as exc:
        ap.parse_args(['--trajectory', 'square'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown trajectory 'square'; one of circle, figure_eight" in err

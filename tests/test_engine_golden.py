"""Refactors keep every bake's output: the golden cases (tests/golden.py) against the arrays
saved before the change. On the machine that saved them the bakes are bit-identical; the
bound (a few float32 ulps of the largest value) only allows for another CPU's code generation."""

import numpy as np
import pytest

import golden
import reference as ref

SAVED = np.load(golden.PATH)
BAKED = {}


@pytest.fixture(scope='module')
def baked():
    if not BAKED:
        BAKED.update(golden.bake_all(ref.engine()))
    return BAKED


@pytest.mark.parametrize('name', sorted(SAVED.files))
def test_bake_matches_the_saved_output(baked, name):
    expected = SAVED[name]
    ref.compare(f'golden_{name}', baked[name], expected, max_abs=4e-7 * float(expected.max()))


def test_every_case_is_saved(baked):
    assert sorted(baked) == sorted(SAVED.files)

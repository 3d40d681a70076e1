"""The paper's metrics: Table 7 reproduced from Table 6's counts."""

import pytest
from hypothesis import given, strategies as st

from soarguide.evaluation.metrics import Confusion, wilson_interval

# Table 6 (TP, TN, FP, FN) and Table 7 (TPR, TNR, PPV, NPV, ACC, BA, F1).
TABLE_6 = {1: (1438, 4209, 451, 358), 2: (38, 1341, 18, 22), 3: (33, 1231, 167, 70), 4: (382, 747, 208, 164),
           5: (441, 875, 109, 76), 6: (773, 506, 132, 90), 7: (804, 868, 152, 134)}
TABLE_7 = {1: (0.801, 0.903, 0.761, 0.922, 0.875, 0.852, 0.781), 2: (0.633, 0.987, 0.679, 0.984, 0.972, 0.810, 0.655),
           3: (0.320, 0.881, 0.165, 0.946, 0.842, 0.601, 0.218), 4: (0.700, 0.782, 0.648, 0.820, 0.752, 0.741, 0.673),
           5: (0.853, 0.889, 0.802, 0.920, 0.877, 0.871, 0.827), 6: (0.896, 0.793, 0.854, 0.849, 0.852, 0.844, 0.874),
           7: (0.857, 0.851, 0.841, 0.866, 0.854, 0.854, 0.849)}


@pytest.mark.parametrize("subset", sorted(TABLE_6))
def test_table_7_from_table_6(subset):
    c = Confusion(*TABLE_6[subset])
    got = tuple(round(getattr(c, k), 3) for k in ("tpr", "tnr", "ppv", "npv", "acc", "ba", "f1"))
    assert got == pytest.approx(TABLE_7[subset], abs=0.0011)


def test_undefined_rates_are_noted_not_raised():
    d = Confusion(tp=0, tn=5, fp=0, fn=0).to_dict()
    assert d["tpr"] is None and d["ba"] is None and d["tnr"] == 1.0
    assert any("tpr undefined" in n for n in d["notes"])


def test_wilson_interval_known_value():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(0, 0) is None


@given(st.integers(0, 500), st.integers(1, 500))
def test_wilson_interval_contains_the_estimate(k, extra):
    n = k + extra
    lo, hi = wilson_interval(k, n)
    assert 0 <= lo <= k / n <= hi <= 1


def test_wilson_interval_edges_are_exact():
    assert wilson_interval(0, 283)[0] == 0.0
    assert wilson_interval(283, 283)[1] == 1.0

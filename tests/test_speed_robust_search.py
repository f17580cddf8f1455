"""The robust NOILC weight search with each cutoff's |F|^2 terms formed once (designer.synthesis.ilc.noilc.robust).

Checked against the evaluation it replaces: ``|F|^2`` on the grids and the
prediction's bins and ``Wr`` by :func:`required_input_weight` for every
point. The same operations run on the same numbers, so the costs are equal,
not merely close.
"""

from __future__ import annotations

import numpy as np

from designer.synthesis.ilc.noilc.contraction import CaseGrid, required_input_weight
from designer.synthesis.ilc.noilc.robust import _GRID_FC, _GRID_WS, _Prediction, _Search
from designer.synthesis.ilc.noilc.spec import RobustNoilcSpec

TS_S = 1 / 26400


def _search() -> _Search:
    rng = np.random.default_rng(5)
    grids = {}
    for c in range(3):
        f = np.sort(rng.uniform(1.0, 0.5 / TS_S, 400))
        grids[f"c{c}"] = CaseGrid(f_hz=f, mismatch=rng.standard_normal(400) + 1j * rng.standard_normal(400),
                                  gain=rng.uniform(0.0, 2.0, 400))
    fp = np.fft.rfftfreq(600, TS_S)
    pred = _Prediction(f_hz=fp, power=rng.uniform(0.0, 1.0, fp.size), gain=rng.uniform(0.0, 2.0, fp.size), n=600)
    return _Search(grids, pred, RobustNoilcSpec(), TS_S)


def _reference_cost(s: _Search, order: int, x: np.ndarray) -> float:
    ws, fc = 10.0 ** x[0], 10.0 ** x[1]
    wr = required_input_weight(s.grid, s._f2(s.t_grid, fc, order), ws, s.bound)
    return float(s.pred.l2(s._f2(s.t_pred, fc, order), ws, wr, s.updates)[0])


def test_costs_equal_the_per_point_evaluation():
    s = _search()
    lws = np.linspace(s.lo[0], s.hi[0], _GRID_WS)
    lfc = np.linspace(s.lo[1], s.hi[1], _GRID_FC)
    for order in (1, 3):
        for b in lfc[::3]:
            shaped = s._shaped(10.0 ** b, order)
            for a in lws[::3]:
                x = np.array([a, b])
                want = _reference_cost(s, order, x)
                assert s.cost(order, x, shaped) == want
                assert s.cost(order, x) == want
        x = np.array([0.3 * s.lo[0] + 0.7 * s.hi[0], 0.6 * s.lo[1] + 0.4 * s.hi[1]])
        ws, fc, wr = s.weights(order, *x)
        assert wr == required_input_weight(s.grid, s._f2(s.t_grid, fc, order), ws, s.bound)


def test_best_point_equals_the_per_point_search():
    s, ref = _search(), _search()
    for order in (1, 2):
        lws = np.linspace(ref.lo[0], ref.hi[0], _GRID_WS)
        lfc = np.linspace(ref.lo[1], ref.hi[1], _GRID_FC)
        vals = np.array([[_reference_cost(ref, order, np.array([a, b])) for b in lfc] for a in lws])
        cost, x = s.best(order)
        assert cost <= vals.min()
        assert s.cost(order, x) == _reference_cost(ref, order, x) == cost

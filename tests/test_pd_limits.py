"""The PD search's verdict without the margin records equals the limits checked on :func:`loop_margins`."""

from __future__ import annotations

import itertools

import numpy as np

from designer.synthesis.dob.margins import loop_margins
from designer.synthesis.dob.pd import LoopSpec, _feasible, _meets_limits

TS = 1 / 26400.0


def _plant(f: np.ndarray) -> np.ndarray:
    """A double integrator with two lightly damped resonances and a delay (loops with 1-3 crossovers)."""
    s = 2j * np.pi * f
    g = 1e8 / s ** 2
    for fn, z in ((4100.0, 0.02), (8200.0, 0.01)):
        wn = 2 * np.pi * fn
        g = g * wn ** 2 / (s ** 2 + 2 * z * wn * s + wn ** 2)
    return g * np.exp(-s * 1.5 * TS)


def test_verdict_matches_the_margins():
    f = np.geomspace(1.0, 13000.0, 3000)
    p = _plant(f)
    beta = np.exp(-2 * np.pi * 6000.0 * TS)
    zi = np.exp(-2j * np.pi * f * TS)
    d = (1 - zi) / TS * (1 - beta) / (1 - beta * zi)
    inner = 0.5 + 0.6j * np.sin(f / 900.0)  # an arbitrary S_DOB, so that the output limit binds somewhere
    specs = [LoopSpec(), LoopSpec(single_crossover=False), LoopSpec(output_sensitivity_peak_max_db=4.0),
             LoopSpec(phase_margin_min_deg=45.0, gain_margin_min_db=3.0, sensitivity_peak_max_db=4.0)]
    verdicts = set()
    for fx, r, k in itertools.product(np.geomspace(100, 4000, 13), (0.2, 0.5, 1.0), (0.7, 1.0, 1.4)):
        zx = np.exp(-2j * np.pi * fx * TS)
        cx = 1 + (1 - zx) / TS * (1 - beta) / (1 - beta * zx) / (2 * np.pi * r * fx)
        kp = k / abs(cx * _plant(np.array([fx]))[0])  # |L(f_x)| = k
        loop = kp * (1 + d / (2 * np.pi * r * fx)) * p
        for spec, s_dob in itertools.product(specs, (None, inner)):
            inner_db = None if s_dob is None else 20 * np.log10(np.abs(s_dob))
            expect = _feasible(loop_margins(f, loop, s_dob), spec)
            assert _meets_limits(f, loop, inner_db, spec) == expect, (fx, r, kp, spec)
            verdicts.add(expect)
    assert verdicts == {True, False}  # both outcomes are exercised

"""The memo of an FIR's frequency responses (designer.lti.noncausal.Fir.freqresp).

A response found again is the one computed the first time: bitwise the
response a fresh filter with the same taps computes, never changed by what a
caller does with an earlier result, and not carried into a copy.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np

from designer.lti import noncausal
from designer.lti.noncausal import Fir, Noncausal

TS_S = 1 / 26400


def _fir() -> Fir:
    rng = np.random.default_rng(3)
    return Fir(rng.standard_normal(61), TS_S, 30)


def _direct(fir: Fir, f_hz: np.ndarray) -> np.ndarray:
    """The same evaluation without any memo (checked against the definition in tests/test_ilc_fit.py)."""
    return noncausal.fir_freqresp(fir.taps, fir.preview_samples, f_hz, fir.ts_s)


def test_repeated_responses_are_bitwise_the_first():
    fir = _fir()
    grids = [np.linspace(0.0, 0.5 / TS_S, 800), np.geomspace(1.0, 0.5 / TS_S, 300)]
    first = [fir.freqresp(f) for f in grids]
    for f, h in zip(grids, first):
        assert h.tobytes() == _direct(fir, f).tobytes()
        again = fir.freqresp(np.array(f))  # an equal grid in another array
        assert again.tobytes() == h.tobytes()


def test_a_caller_changing_a_response_does_not_change_the_memo():
    fir = _fir()
    f = np.linspace(0.0, 0.5 / TS_S, 100)
    h = fir.freqresp(f)
    h *= 0.0
    assert fir.freqresp(f).tobytes() == _direct(fir, f).tobytes()


def test_noncausal_responses_and_copies():
    nc = Noncausal(Fir(_fir().taps, TS_S), 30)
    f = np.linspace(0.0, 0.5 / TS_S, 200)
    want = nc.freqresp(f)
    assert nc.freqresp(f).tobytes() == want.tobytes()
    for dup in (pickle.loads(pickle.dumps(nc)), copy.deepcopy(nc)):
        assert "_responses" not in dup.causal.__dict__
        assert dup.freqresp(f).tobytes() == want.tobytes()


def test_memo_is_bounded():
    fir = _fir()
    for k in range(noncausal._RESPONSE_MEMO_MAX + 5):
        fir.freqresp(np.array([float(k)]))
    assert len(fir.__dict__["_responses"]) <= noncausal._RESPONSE_MEMO_MAX

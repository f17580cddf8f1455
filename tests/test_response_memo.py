"""The kept responses of ss_freqresp and Zpk.freqresp (designer.lti._common.ResponseMemo).

Checked against the computations they keep: a repeated request returns the
numbers of a fresh evaluation (SchurResponse, Zpk.evaluate), equal and not
merely close, as a writable array of the caller's own; the memo drops its
least recently used arrays beyond its size.
"""

from __future__ import annotations

import numpy as np

from designer.lti._common import ResponseMemo, array_key
from designer.lti.frequency import SchurResponse, resonance_grid, ss_freqresp
from designer.lti.zpk import Zpk
from designer.plants import NSS_TS_S
from designer.plants.spec import PlantSpec, build_plant

TS = NSS_TS_S


def test_ss_freqresp_repeats_the_fresh_schur_response():
    ss = build_plant(PlantSpec(), TS).discrete.ss
    f = resonance_grid(1.0, 0.5 / TS * (1 - 1e-5), 400, ss.poles(), TS, 5)
    fresh = SchurResponse(ss)(f)
    first = ss_freqresp(ss, f)
    first[:] = 0.0  # the caller's own copy
    again = ss_freqresp(ss, f)
    np.testing.assert_array_equal(again, fresh)
    assert again.flags.writeable
    np.testing.assert_array_equal(ss_freqresp(ss, f[:7]), SchurResponse(ss)(f[:7]))


def test_zpk_freqresp_repeats_the_fresh_evaluation():
    z = Zpk(np.array([0.9, 0.5 + 0.3j, 0.5 - 0.3j]), np.array([0.2, 0.95, -0.4]), 1.7, TS)
    f = np.linspace(0.0, 0.5 / TS, 333)
    fresh = z.evaluate(np.exp(2j * np.pi * f * TS))
    first = z.freqresp(f)
    np.testing.assert_array_equal(first, fresh)
    first[:] = 0.0
    np.testing.assert_array_equal(z.freqresp(f), fresh)
    other = Zpk(z.zeros, z.poles, -1.7, TS)  # a different gain is a different request
    np.testing.assert_array_equal(other.freqresp(f), -fresh)
    cont = Zpk(np.array([-10.0]), np.array([-1.0, -100.0]), 3.0, None)
    np.testing.assert_array_equal(cont.freqresp(f[:20]), cont.evaluate(2j * np.pi * f[:20]))


def test_memo_keeps_at_most_its_size_least_recent_dropped():
    memo = ResponseMemo(max_bytes=3 * 800)
    calls = []

    def make(i):
        def compute():
            calls.append(i)
            return np.full(100, float(i))
        return compute

    for i in range(3):
        memo.get(array_key(i), make(i))
    memo.get(array_key(0), make(0))  # 0 is now the most recent
    memo.get(array_key(3), make(3))  # drops 1
    assert calls == [0, 1, 2, 3]
    memo.get(array_key(0), make(0))
    memo.get(array_key(1), make(1))
    assert calls == [0, 1, 2, 3, 1]
    assert array_key(np.array([0.0])) != array_key(np.array([-0.0]))

"""``docs/api.md`` runs (its examples are doctests) and ``designer.load`` in a fresh interpreter.

The examples load the committed example run (``reports/example/``); the
fresh-interpreter check also proves that ``import designer`` does not import
python-control or the solvers, and that ``designer.load`` resolves lazily.
"""

from __future__ import annotations

import doctest
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import tol
from designer.export.coefficients import filter_from_record, filter_record
from designer.lti import Fir, Noncausal, Sos
from test_export_filters import TS_S, dob_filters

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "reports" / "example" / "coefficients.json"
needs_example = pytest.mark.skipif(not EXAMPLE.is_file(), reason="reports/example/coefficients.json not present")


@needs_example
def test_api_page_examples_run(monkeypatch):
    monkeypatch.chdir(ROOT)
    res = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                           optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 20 and res.failed == 0


@needs_example
def test_load_in_a_fresh_interpreter():
    code = ("import sys, designer\n"
            "heavy = [m for m in ('control', 'casadi', 'cvxpy', 'numba', 'matplotlib', 'dask') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            f"d = designer.load({str(EXAMPLE.parent)!r})\n"
            "loop = d.closed_loops['shaped']\n"
            "print(len(d.filters), len(loop), 'control' in sys.modules)\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    n_filters, n_cases, control_loaded = out.stdout.split()
    assert int(n_filters) >= 10 and int(n_cases) >= 1 and control_loaded == "True"


def test_records_read_back_as_the_same_filters():
    """filter_from_record inverts filter_record: same responses (the scipy/python-control oracle below)."""
    f = dob_filters()
    f_hz = np.geomspace(1.0, 13000.0, 200)
    cases = {"zpk": f["q"], "sos": Sos([[0.2, 0.1, 0.0, 1.0, -0.5, 0.06]], TS_S, 2),
             "fir": f["zphase"].causal, "noncausal": f["zphase"],
             "noncausal_sos": Noncausal(Sos([[1.0, -0.5, 0.0, 1.0, 0.2, 0.0]], TS_S), 3)}
    for name, obj in cases.items():
        back = filter_from_record(filter_record(obj, "A", "A"))
        np.testing.assert_allclose(back.freqresp(f_hz), obj.freqresp(f_hz), rtol=tol(1e-8), atol=tol(1e-11),
                                   err_msg=name)
        z = np.exp(2j * np.pi * f_hz * TS_S)
        np.testing.assert_allclose(back.to_control()(z), obj.freqresp(f_hz), rtol=tol(1e-8), atol=tol(1e-10),
                                   err_msg=name)


def test_to_control_of_fir_and_improper_preview():
    fir = Fir([0.25, 0.5, 0.25], TS_S, preview_samples=5)
    num, den = fir.num_den()
    assert num.size == 6 and den.size == 1  # z^5 (0.25 + 0.5 z^-1 + 0.25 z^-2) = 0.25 z^5 + 0.5 z^4 + 0.25 z^3
    f_hz = np.array([10.0, 3000.0])
    np.testing.assert_allclose(fir.to_control()(np.exp(2j * np.pi * f_hz * TS_S)), fir.freqresp(f_hz), rtol=tol(1e-8))


@needs_example
def test_fir_sections_filter_as_the_taps_or_are_withheld():
    """An FIR's ``sos`` filters a signal as ``lfilter(taps, 1)`` does; a long stable inverse has none."""
    import scipy.signal as sig

    import designer

    d = designer.load(EXAMPLE)
    x = np.random.default_rng(0).standard_normal(2000)
    firs = {n: f for n, f in d.filters.items()
            if isinstance(f.system.causal if isinstance(f.system, Noncausal) else f.system, Fir)}
    assert {"ilc.learning", "ilc.q_ilc", "feedforward.zpet_series"} <= set(firs)
    for name, f in firs.items():
        taps = np.asarray((f.system.causal if isinstance(f.system, Noncausal) else f.system).taps)
        if f.sos is None:
            assert taps.size > 100, name  # only long FIRs are withheld
            continue
        y_taps = sig.lfilter(taps, 1.0, x)
        assert np.max(np.abs(sig.sosfilt(f.sos, x) - y_taps)) <= tol(1e-8) * np.max(np.abs(y_taps)), name
    assert d.filters["feedforward.zpet_series"].sos is None

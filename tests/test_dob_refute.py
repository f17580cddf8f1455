"""Branch and bound in the notch parameters: the refutation of a target cutoff is valid, and not vacuous.

Oracles: dense random sampling of the box and of every refuted sub-box,
evaluated by the search's own exact cutoff (both limits checked at every
point, :meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.evaluate`),
and the matched notch response of
:func:`~designer.synthesis.dob.joint.evaluate.notch_response` for the envelopes.
"""

from __future__ import annotations

import numpy as np
import pytest
from _dob_helpers import S_DB, small_structure_problem

from designer.plants import NSS_TS_S
from designer.synthesis.dob.joint.evaluate import notch_response
from designer.synthesis.dob.joint.reach import cutoff_reachable
from designer.synthesis.dob.joint.refute import BoxRefuter
from designer.synthesis.dob.joint.spec import Structure

TS = NSS_TS_S


@pytest.fixture(scope="module")
def small():
    pr = small_structure_problem()
    return pr, BoxRefuter(pr.bounds, S_DB)


def _sample(pr, st, box, n, rng):
    """``n`` random parameter sets of ``st`` inside ``box`` (x >= zeta), as the evaluator's batch."""
    ev = pr.ev
    p = ev.params(b=n)
    for k, i in enumerate(st.modes):
        (xl, xh), (zl, zh), (cl, ch) = box[k]
        z = np.exp(rng.uniform(np.log(zl), np.log(zh), n)) if zh > zl else np.full(n, zl)
        lo = np.log(np.maximum(z, xl))
        x = np.exp(rng.uniform(lo, np.maximum(lo, np.log(xh))))
        p[:, 0, i], p[:, 1, i] = x, z
        p[:, 2, i] = rng.uniform(cl, ch, n) if ch > cl else cl
    return p


def _cutoffs(pr, st, box, n, rng):
    return pr.ev.evaluate(st, _sample(pr, st, box, n, rng))[1]


def test_envelope_contains_every_sampled_notch(small):
    pr, ref = small
    rng = np.random.default_rng(5)
    ev = pr.ev
    for i, row in ((1, np.array([[0.001, 0.9], [0.001, 0.1], [0.95, 1.05]])),
                   (0, np.array([[0.05, 0.3], [0.02, 0.04], [0.99, 1.01]]))):
        m_lo, m_hi, p_lo, p_hi = ref.envelope(i, row)
        n = 300
        z = np.exp(rng.uniform(np.log(row[1, 0]), np.log(row[1, 1]), n))
        x = np.exp(rng.uniform(np.log(np.maximum(z, row[0, 0])), np.log(row[0, 1])))
        c = rng.uniform(row[2, 0], row[2, 1], n)
        g = notch_response(ref.uth, (ev.f_mode[i] * c)[:, None], z[:, None], x[:, None], ev.ts)
        assert np.all(np.abs(g) >= m_lo[None, :]) and np.all(np.abs(g) <= m_hi[None, :])
        assert np.all(np.angle(g) >= p_lo[None, :]) and np.all(np.angle(g) <= p_hi[None, :])


def test_refuted_boxes_hold_no_design_at_the_target(small):
    """Dense sampling of the box and of every refuted sub-box finds no design at or above the refuted target."""
    pr, ref = small
    rng = np.random.default_rng(11)
    st = Structure((0, 1), 3, "binomial3")
    fub = float(pr.bounds.structure_bound(st.modes, ["binomial3"], [st.delay])[1][0, 0])
    root = ref.root_box(st.modes)
    target = 0.9 * fub  # below the small-gain bound of the whole box: the sub-boxes decide
    r = ref.refute(st, target, fub, max_leaves=1500, keep_leaves=True)
    assert r.refuted and r.leaves > 1 and r.refuted_boxes
    assert np.max(_cutoffs(pr, st, root, 3000, rng)) < target
    for b in r.refuted_boxes[:: max(1, len(r.refuted_boxes) // 60)]:
        assert np.max(_cutoffs(pr, st, b, 40, rng)) < target


def test_box_with_a_feasible_design_is_never_refuted(small):
    """A box around a design feasible at f_c is not refuted at f_c (the whole box, and a small one)."""
    pr, ref = small
    rng = np.random.default_rng(2)
    st = Structure((0, 1), 2, "binomial3")
    root = ref.root_box(st.modes)
    p = _sample(pr, st, root, 200, rng)
    fc = pr.ev.evaluate(st, p)[1]
    k = int(np.argmax(fc))
    fub = float(pr.bounds.structure_bound(st.modes, ["binomial3"], [st.delay])[1][0, 0])
    box = root.copy()
    for n, i in enumerate(st.modes):
        x, z, c = p[k, 0, i], p[k, 1, i], p[k, 2, i]
        box[n] = [[x / 1.01, x * 1.01], [z / 1.01, z * 1.01], [c - 1e-3, c + 1e-3]]
    box = np.clip(box, root[:, :, :1], root[:, :, 1:])
    for b in (root, box):
        r = ref.refute(st, fc[k] * (1 - 1e-6), fub, max_leaves=300, box=b)
        assert not r.refuted and r.bound_hz >= fc[k] * (1 - 1e-6)


def test_reachability_of_the_small_problem(small):
    """Every structure is refuted at 1.4x the best sampled cutoff, or left open with a bound above the target."""
    pr, _ = small
    rng = np.random.default_rng(4)
    best = max(float(np.max(_cutoffs(pr, Structure((0, 1), m, "binomial3"), BoxRefuter(pr.bounds, S_DB).root_box(
        (0, 1)), 300, rng))) for m in (2, 3))
    r = cutoff_reachable(pr, 1.4 * best, s_max_db=S_DB, max_leaves=300)
    assert r.by_small_gain + r.by_sdob + len(r.open_structures) == 2 * 4
    assert all(b >= r.target_hz for b in r.open_bounds_hz)
    assert r.max_bound_hz >= r.target_hz * (1 - 1e-12)


def test_reach_summary_and_words_name_the_bound_and_the_limit(small):
    """``dob.deployed.reach.*`` and the report's sentence carry the proof's state (open structures, bound, limit)."""
    from types import SimpleNamespace

    from designer.report.sections.dob_deployed import _reach_summary, _reach_text

    pr, _ = small
    r = cutoff_reachable(pr, 2900.0, s_max_db=S_DB, max_leaves=5)
    j = SimpleNamespace(reach=r, candidates=pr.cands, optimum=SimpleNamespace(margin=pr.spec.margin),
                        design=SimpleNamespace(q_cutoff_hz=2000.0))
    s = _reach_summary(j)
    assert s["target_hz"] == 2900.0 and s["open"] == len(r.open_structures)
    assert s["proved_impossible"] == r.proved_impossible and s["binding"] in ("small-gain", "S_DOB")
    assert s["bound_hz"] == r.max_bound_hz and s["leaves"] == r.leaves
    text = _reach_text(j)
    assert "Target cutoff 2900 Hz" in text
    assert ("not proved out of reach" in text) == (not r.proved_impossible)


def test_band_local_proof_is_valid_and_not_vacuous(small):
    """On the points of one band only: refuted boxes hold no design at the target; a feasible design's box stays open."""
    pr, _ = small
    rng = np.random.default_rng(12)
    st = Structure((0, 1), 3, "binomial3")
    fub = float(pr.bounds.structure_bound(st.modes, ["binomial3"], [st.delay])[1][0, 0])
    whole = BoxRefuter(pr.bounds, S_DB)
    root = whole.root_box(st.modes)
    p = _sample(pr, st, root, 300, rng)
    fc = pr.ev.evaluate(st, p)[1]
    k = int(np.argmax(fc))
    band = (0.5 * fc[k], 3.0 * fc[k])
    ref = BoxRefuter(pr.bounds, S_DB, band_hz=band)
    assert ref.points(st, root)[0].size < whole.points(st, root)[0].size
    r = ref.refute(st, fc[k] * (1 - 1e-6), fub, max_leaves=200)
    assert not r.refuted and r.bound_hz >= fc[k] * (1 - 1e-6)
    target = 0.9 * fub
    r = ref.refute(st, target, fub, max_leaves=800, keep_leaves=True)
    assert r.refuted_boxes  # the band's points alone refute sub-boxes
    for b in r.refuted_boxes[:: max(1, len(r.refuted_boxes) // 40)]:
        assert np.max(_cutoffs(pr, st, b, 40, rng)) < target

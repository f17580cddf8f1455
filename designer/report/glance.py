"""The report's first section, "Design at a glance": the deployed design, its certificates, the findings, the
key numbers beside the published ones.

Everything is read from what the stages already produced (the run's summary
keys, its certificates and its published rows); nothing is designed or
simulated again. A row whose keys a run does not have (a problem kind
without a DOB, without ILC) is left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from designer.report.blocks import Certificate

__all__ = ["Glance", "glance", "published_status", "CLOSE_REL"]

#: A run's number is "close" to the published one within this relative difference.
CLOSE_REL = 0.10


@dataclass(frozen=True, kw_only=True)
class Glance:
    """What the first section of the report shows.

    Parameters
    ----------
    design : tuple of (str, str)
        ``(item, value)`` rows of the deployed design.
    certificates : tuple of Certificate
        The deployed design's certificates, failures first.
    others : tuple of Certificate
        The replica and study checks, failures first.
    findings : tuple of Certificate
        Failed replica and study checks.
    published : tuple of tuple
        ``(quantity, report, this run, status, explanation)``.
    """

    design: tuple[tuple[str, str], ...] = ()
    certificates: tuple[Certificate, ...] = ()
    others: tuple[Certificate, ...] = ()
    findings: tuple[Certificate, ...] = ()
    published: tuple[tuple[Any, ...], ...] = ()

    @property
    def n_failed(self) -> int:
        """Failed deployed certificates."""
        return sum(not c.passed for c in self.certificates)


def _get(d: Mapping, path: str) -> Any:
    """``d["a"]["b"]`` for ``"a.b"``; None when a key is missing."""
    cur: Any = d
    for k in path.split("."):
        if not isinstance(cur, Mapping) or k not in cur:
            return None
        cur = cur[k]
    return cur


def _num(v: Any, fmt: str = ".4g", unit: str = "") -> str | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        return None
    return f"{v:{fmt}}{(' ' + unit) if unit else ''}"


def _kp(lp: Mapping) -> str | None:
    v = _num(lp.get("kp"), ".4g", str(lp.get("gain_unit", "")))
    return None if v is None else f"Kp {v}"


def _join(*parts: str | None) -> str | None:
    got = [p for p in parts if p]
    return "; ".join(got) if got else None


def _dob_rows(s: Mapping) -> list[tuple[str, str | None]]:
    dep = _get(s, "dob.deployed") or {}
    joint = dep.get("design") == "joint"
    structure = dep.get("structure") if joint else (
        f"the report's replica ({dep.get('replica_cutoff', _get(s, 'dob.deploy'))} cutoff)" if dep else None)
    notches = _get(s, "shaping.notch_f_hz") if not joint else [n["f_hz"] for n in dep.get("notches", [])]
    if structure and notches is not None:
        structure += "; notch centres " + (", ".join(f"{f:.0f}" for f in notches) + " Hz" if notches else "none")
    q = _join(dep.get("q_family") if joint else _get(s, "dob.shaped_q_family"),
              _num(dep.get("q_cutoff_hz") if joint else dep.get("shaped_q_cutoff_hz"), ".0f", "Hz cutoff"))
    delay = _num(dep.get("shaped_delay_total_samples"), "d", "samples in G_n")
    if delay and dep.get("delay_added_samples") is not None:
        delay += f" ({dep['delay_added_samples']} added)"
    return [("DOB structure", structure), ("Q family and cutoff", q), ("nominal-model delay", delay)]


def _loop_rows(s: Mapping) -> list[tuple[str, str | None]]:
    lp = _get(s, "loop") or {}
    if not lp:
        return []
    out_peak = lp.get("max_output_sensitivity_peak_db")
    unstable = lp.get("unstable_cases") or []
    stable = (f"{lp.get('stable_cases')}/{lp.get('total_cases')} plant cases stable"
              + (f" (unstable: {', '.join(unstable)})" if unstable else "")) if lp.get("total_cases") else None
    return [
        ("PD crossover", _join(_num(lp.get("crossover_hz"), ".0f", "Hz"),
                               _kp(lp))),
        ("loop at the PD output (worst over the cases)",
         _join(_num(lp.get("worst_phase_margin_deg"), ".1f", "deg phase margin"),
               _num(lp.get("worst_gain_margin_db"), ".1f", "dB gain margin"),
               _num(lp.get("max_sensitivity_peak_db"), ".2f", "dB peak |S|"))),
        ("loop at the plant input and output (worst over the cases)",
         _join(_num(lp.get("plant_worst_phase_margin_deg"), ".1f", "deg phase margin"),
               _num(lp.get("plant_worst_gain_margin_db"), ".1f", "dB gain margin"),
               _num(out_peak, ".2f", "dB peak |S S_DOB|"))),
        ("closed loop", stable),
    ]


def _ilc_rows(s: Mapping) -> list[tuple[str, str | None]]:
    il = _get(s, "ilc")
    if not il:
        return []
    conv = il.get("convergence") or {}
    q = il.get("q") or {}
    pre = [(_get(s, f"export.filters.{k}.preview_samples"), name)
           for k, name in (("ilc_learning", "L"), ("ilc_q_ilc", "Q_ILC"))]
    preview = _join(*(f"{name}: {v} samples" for v, name in pre if isinstance(v, int))) or None
    rho = _num(conv.get("rho_max"), ".6g")
    return [
        ("ILC learning model", conv.get("learning_model")),
        ("Q_ILC bandwidth and taps", _join(_num(q.get("bandwidth_hz"), ".0f", "Hz"), _num(q.get("taps"), "d", "taps"))),
        ("ILC preview", preview),
        ("ILC convergence (eq. 4.9)", _join(
            f"{conv.get('cases_passed')}/{conv.get('cases_total')} cases" if conv.get("cases_total") else None,
            f"max rho {rho} (worst: {conv.get('worst_case')})" if rho else None)),
    ]


def design_rows(summary: Mapping) -> tuple[tuple[str, str], ...]:
    """The deployed design's rows of the at-a-glance table, from the run's summary keys.

    Parameters
    ----------
    summary : mapping
        The run's ``summary.json`` content.
    """
    rows = [*_dob_rows(summary), *_loop_rows(summary), *_ilc_rows(summary)]
    return tuple((k, v) for k, v in rows if v)


def _numbers(v: Any) -> list[float] | None:
    vals = v if isinstance(v, (list, tuple)) else [v]
    if not vals or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in vals):
        return None
    return [float(x) for x in vals]


def published_status(report: Any, run: Any) -> str:
    """``close`` (every number within :data:`CLOSE_REL`), ``differs`` or ``not comparable``.

    Parameters
    ----------
    report, run : Any
        The published value and this run's (a number or a list of numbers).
    """
    a, b = _numbers(report), _numbers(run)
    if a is None or b is None or len(a) != len(b):
        return "not comparable"
    close = all(abs(y - x) <= CLOSE_REL * max(abs(x), 1e-12) for x, y in zip(a, b))
    return "close" if close else "differs (see explanation)"


def glance(summary: Mapping, certificates: Sequence[Certificate], published: Sequence[tuple]) -> Glance:
    """The at-a-glance view of a run.

    Parameters
    ----------
    summary : mapping
        The run's summary keys.
    certificates : sequence of Certificate
        Every certificate of the run, in stage order.
    published : sequence of tuple
        ``(quantity, report, this run, explanation)`` rows of the stages.
    """
    deployed = [c for c in certificates if c.role == "deployed"]
    ordered = tuple(sorted(deployed, key=lambda c: c.passed))  # stable: failures first, stage order kept
    others = tuple(sorted((c for c in certificates if c.role != "deployed"), key=lambda c: c.passed))
    findings = tuple(c for c in others if not c.passed)
    pub = tuple((q, rep, run, published_status(rep, run), why) for q, rep, run, why in published)
    return Glance(design=design_rows(summary), certificates=ordered, others=others, findings=findings, published=pub)

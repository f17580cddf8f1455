"""Words of the comparison section on the constrained NOILC's limits against the first trial (the limits diagnosis).

Reads ``compare.noilc_constrained.diagnosis`` (:func:`~designer.simulation.compare.diagnosis_record`):
a sentence with the numbers, a study certificate (a finding when the limits
exclude the first trial) and a terminal line in that case.
"""

from __future__ import annotations

from collections.abc import Mapping

from designer.report.blocks import Certificate, Text

__all__ = ["CERTIFICATE", "diagnosis_sentence", "exclusion_text", "diagnosis_certificates", "diagnosis_headline"]

#: Name of the study check that the first trial lies within the limits.
CERTIFICATE = "constrained NOILC: the first trial lies within the current limits"


def _diag(summary: Mapping) -> Mapping | None:
    return summary.get("noilc_constrained", {}).get("diagnosis")


def _ms(ranges: list, most: int = 4) -> str:
    txt = ", ".join(f"{a * 1e3:.4g}" if b == a else f"{a * 1e3:.4g}-{b * 1e3:.4g}" for a, b in ranges[:most])
    return f"{txt}{' ...' if len(ranges) > most else ''} ms ({len(ranges)} range{'s' if len(ranges) != 1 else ''})"


def _phases(shares: Mapping) -> str:
    return ", ".join(f"{v:.0%} {k}" for k, v in shares.items() if v > 0)


def _standing(d: Mapping) -> str:
    parts = []
    if d["current_max_a"]:
        parts.append(f"peak |i| {d['first_peak_current_a'] * 1e3:.4g} mA against the limit "
                     f"{d['current_max_a'] * 1e3:.4g} mA ({d['first_peak_over_limit']:.4g} x)")
    if d["current_step_max_a"]:
        parts.append(f"largest |di| {d['first_max_step_a'] * 1e3:.4g} mA per sample against "
                     f"{d['current_step_max_a'] * 1e3:.4g} ({d['first_step_over_limit']:.4g} x)")
    return " and ".join(parts)


def diagnosis_sentence(summary: Mapping) -> str:
    """The limits diagnosis in one paragraph (empty without it).

    Parameters
    ----------
    summary : Mapping
        The stage's ``compare`` summary.
    """
    d = _diag(summary)
    if d is None:
        return ""
    txt = (f" Limits against the first trial (designer.synthesis.ilc.noilc.feasibility): its {_standing(d)}; "
           + ("it lies within the limits, so every update can keep the error it starts from and the constrained "
              "error cannot rise on the nominal model." if d["first_within_limits"] else
              "it exceeds them, so no input within the limits keeps its error and a monotone decrease from trial 1 "
              "is impossible by construction."))
    if d["min_error_l2_tp"] is None:
        return txt + f" The smallest error within the limits was not computed: {d['status']}."
    txt += (f" The smallest error any input within the limits gives on the model (the QP with the change weight at "
            f"{d['min_error_change_weight']:g} instead of 0, its change term {d['min_error_change_term']:.2g} TP^2) "
            f"is {d['min_error_l2_tp']:.4g} TP (l2), against the first trial's {d['first_l2_tp']:.4g} TP")
    if d["final_l2_tp"] is not None:
        txt += (f"; the last constrained trial reaches {d['final_l2_tp']:.4g} TP ({d['final_over_min_error']:.4g} x "
                f"that smallest error)")
    if d["binding_samples"]:
        txt += (f". At that input the amplitude limit binds on {d['binding_samples']} samples in "
                f"{_ms(d['binding_ranges_s'])}: {_phases(d['binding_phases'])} of the reference")
    if d["exceed_ranges_s"]:
        txt += (f"; the first trial exceeds it in {_ms(d['exceed_ranges_s'])} ({_phases(d['exceed_phases'])} of "
                f"the reference)")
    return txt + "."


def exclusion_text(summary: Mapping) -> Text | None:
    """The finding stated up front when the limits exclude the first trial (``None`` otherwise).

    Parameters
    ----------
    summary : Mapping
        The stage's ``compare`` summary.
    """
    d = _diag(summary)
    if d is None or d["first_within_limits"]:
        return None
    low = (f" The smallest error within them on the model is {d['min_error_l2_tp']:.4g} TP (l2) against the first "
           f"trial's {d['first_l2_tp']:.4g} TP." if d["min_error_l2_tp"] is not None else "")
    return Text(f"Finding: the current limits of the constrained NOILC exclude the first trial (its "
                f"{_standing(d)}). No input within the limits keeps the first trial's error, so the constrained "
                f"error cannot decrease monotonically from trial 1 whatever the solver does." + low
                + " Limits that contain the first trial and bind in learning: [compare] current_limit_rule = "
                  "'between'.")


def diagnosis_certificates(summary: Mapping) -> list[Certificate]:
    """The study check that the first trial lies within the limits (a finding when it does not).

    Parameters
    ----------
    summary : Mapping
        The stage's ``compare`` summary.
    """
    d = _diag(summary)
    if d is None:
        return []
    note = "" if d["first_within_limits"] else (
        "no input within the limits keeps the first trial's error"
        + (f": the smallest error within them is {d['min_error_l2_tp']:.4g} TP against {d['first_l2_tp']:.4g} TP"
           if d["min_error_l2_tp"] is not None else ""))
    return [Certificate(CERTIFICATE, bool(d["first_within_limits"]), _standing(d), "<= 1 x each limit", note,
                        role="study")]


def diagnosis_headline(summary: Mapping) -> list[str]:
    """A terminal line when the limits exclude the first trial.

    Parameters
    ----------
    summary : Mapping
        The stage's ``compare`` summary.
    """
    d = _diag(summary)
    if d is None or d["first_within_limits"]:
        return []
    low = (f"; smallest error within them {d['min_error_l2_tp']:.4g} TP vs the first trial's {d['first_l2_tp']:.4g} TP"
           if d["min_error_l2_tp"] is not None else "")
    return [f"ILC comparison: the constrained NOILC's current limits exclude the first trial ({_standing(d)}){low}"]

"""Aggregation of robustness-campaign results (pure functions on a column table).

A campaign produces one row per run: identifiers ``run_id``, ``variant``,
``case``, ``seed`` and a flat set of metrics (floats, and the boolean
``stable``). This module turns the rows into

* per-variant distributions of every metric (:func:`aggregate`): mean, std,
  min, max, percentiles 50/90/95/99 and the worst case with the run, plant
  case and seed where it occurred;
* the worst case per plant case (:func:`worst_per_case`), over seeds;
* pass/fail checks of statistics against limits (:func:`check_limits`).

"Worst" depends on the metric: the largest value for errors and norms, the
smallest for ``stable`` (whose mean is the fraction of stable runs). Runs
without a value (NaN: the metric could not be evaluated, e.g. the loop was
unstable) are left out of the statistics and counted in ``n - n_finite``; a
limit check on a metric with such runs fails.

Reports only read these results; nothing here simulates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from designer.errors import SpecError

__all__ = ["MetricInfo", "METRICS", "metric_info", "ResultTable", "Distribution", "aggregate", "worst_per_case",
           "LimitCheck", "check_limits", "ID_COLUMNS", "BOOKKEEPING_COLUMNS", "STATISTICS"]

#: Identifier columns of every row.
ID_COLUMNS = ("run_id", "variant", "case", "seed")
#: Columns describing the execution, not the design (excluded from metrics and comparisons).
BOOKKEEPING_COLUMNS = ("wall_s", "worker")
#: Statistics a limit may refer to.
STATISTICS = ("mean", "std", "min", "max", "p50", "p90", "p95", "p99", "worst")


@dataclass(frozen=True)
class MetricInfo:
    """Meaning of one metric column.

    Parameters
    ----------
    name : str
        Column name (unit in the name).
    unit : str
        Unit (``"TP"``, ``"% TP"``, ``"A"``, ``""``).
    worse : {"high", "low"}
        Direction in which the metric gets worse.
    doc : str
        One-line meaning.
    """

    name: str
    unit: str
    worse: str
    doc: str


_M = [
    ("stable", "", "low", "closed loop asymptotically stable (all poles |z| < 1); mean = fraction stable"),
    ("max_pole_radius", "", "high", "largest closed-loop pole modulus"),
    ("nrpe_3sigma_pct_tp", "% TP", "high", "NSS benchmark: 3 sigma of the non-repeatable position error"),
    ("rpe_pp_pct_tp", "% TP", "high", "NSS benchmark: peak-to-peak of the per-sector mean error"),
    ("error_sigma_pct_tp", "% TP", "high", "sigma of the position error (scored samples)"),
    ("error_max_pct_tp", "% TP", "high", "largest |position error| (scored samples)"),
    ("writing_max_error_tp", "TP", "high", "single spiral: max |e| in the writing region"),
    ("writing_std_error_tp", "TP", "high", "single spiral: sigma of e in the writing region"),
    ("trial_max_error_tp", "TP", "high", "single spiral: max |e| over the whole trial"),
    ("peak_current_a", "A", "high", "largest |plant command| over the trial"),
    ("ilc_l2_first_tp", "TP", "high", "ILC: l2 norm of the true error in trial 1"),
    ("ilc_l2_last_tp", "TP", "high", "ILC: l2 norm of the true error after the last trial"),
    ("ilc_linf_last_tp", "TP", "high", "ILC: linf norm of the true error after the last trial"),
    ("ilc_writing_max_last_tp", "TP", "high", "ILC: max |e| in the writing region, last trial"),
    ("ilc_writing_std_last_tp", "TP", "high", "ILC: sigma of e in the writing region, last trial"),
]
#: Known metrics (a metric not listed gets worse when it grows, unit unknown).
METRICS: Mapping[str, MetricInfo] = {n: MetricInfo(n, u, w, d) for n, u, w, d in _M}


def metric_info(name: str) -> MetricInfo:
    """:class:`MetricInfo` of ``name`` (a default record for metrics not in :data:`METRICS`).

    Parameters
    ----------
    name : str
        Metric column.
    """
    return METRICS.get(name) or MetricInfo(name, "", "high", "")


@dataclass(frozen=True)
class ResultTable:
    """Column table of campaign rows (read-only numpy columns of equal length).

    Parameters
    ----------
    columns : Mapping[str, numpy.ndarray]
        ``run_id``, ``variant``, ``case`` (str), ``seed`` (int), metrics
        (float; ``stable`` bool) and bookkeeping columns.
    present : Mapping[str, numpy.ndarray], optional
        Per column, the rows that have the value at all (a metric a variant
        does not produce, e.g. ILC norms of a loop without learning, is
        absent there; NaN means produced but not evaluable). Default: all.
    """

    columns: Mapping[str, np.ndarray]
    present: Mapping[str, np.ndarray] | None = None

    def __post_init__(self):
        cols = {}
        n = None
        for k, v in self.columns.items():
            a = np.array(v, copy=True)
            if a.ndim != 1:
                raise SpecError(f"column '{k}' must be 1-D, got shape {a.shape}")
            if n is None:
                n = a.size
            elif a.size != n:
                raise SpecError(f"column '{k}' has {a.size} rows, expected {n}")
            a.setflags(write=False)
            cols[k] = a
        for k in ID_COLUMNS:
            if k not in cols:
                raise SpecError(f"result table lacks the identifier column '{k}'")
        pres = {}
        for k, a in cols.items():
            p = np.ones(a.size, bool) if self.present is None or k not in self.present else \
                np.array(self.present[k], bool)
            if p.shape != a.shape:
                raise SpecError(f"presence mask of '{k}' has shape {p.shape}, expected {a.shape}")
            p.setflags(write=False)
            pres[k] = p
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "present", pres)

    @staticmethod
    def from_rows(rows: Sequence[dict]) -> "ResultTable":
        """Table from row dicts; a key missing in a row is NaN there (None for text)."""
        keys: list[str] = []
        for r in rows:
            for k in r:
                if k not in keys:
                    keys.append(k)
        cols, present = {}, {}
        for k in keys:
            vals = [r.get(k) for r in rows]
            present[k] = np.array([v is not None for v in vals], bool)
            sample = next((v for v in vals if v is not None), None)
            if isinstance(sample, (bool, np.bool_)):
                cols[k] = np.array([bool(v) if v is not None else False for v in vals])
            elif isinstance(sample, (int, np.integer)) and k in ("seed",):
                cols[k] = np.array([int(v) for v in vals], dtype=np.int64)
            elif isinstance(sample, (int, float, np.integer, np.floating)):
                cols[k] = np.array([float(v) if v is not None else np.nan for v in vals], dtype=float)
            else:
                cols[k] = np.array(["" if v is None else str(v) for v in vals], dtype=object)
        if not rows:
            cols, present = {k: np.array([], dtype=object) for k in ID_COLUMNS}, None
        return ResultTable(cols, present)

    @property
    def n_rows(self) -> int:
        """Number of rows."""
        return int(self.columns["run_id"].size)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise SpecError(f"no column '{name}'; available: {sorted(self.columns)}")
        return self.columns[name]

    @property
    def metric_names(self) -> tuple[str, ...]:
        """Metric columns (numeric or boolean, not identifiers or bookkeeping)."""
        out = []
        for k, v in self.columns.items():
            if k in ID_COLUMNS or k in BOOKKEEPING_COLUMNS:
                continue
            if v.dtype.kind in "fb":
                out.append(k)
        return tuple(out)

    def sorted(self) -> "ResultTable":
        """Rows ordered by ``run_id`` (the canonical order)."""
        order = np.argsort(self.columns["run_id"].astype(str), kind="stable")
        return ResultTable({k: v[order] for k, v in self.columns.items()},
                           {k: v[order] for k, v in self.present.items()})

    def select(self, mask: np.ndarray) -> "ResultTable":
        """Rows where ``mask`` is true."""
        return ResultTable({k: v[mask] for k, v in self.columns.items()},
                           {k: v[mask] for k, v in self.present.items()})

    def groups(self, by: str = "variant") -> list[str]:
        """Distinct values of column ``by`` in order of first appearance."""
        seen: dict[str, None] = {}
        for v in self.columns[by]:
            seen.setdefault(str(v), None)
        return list(seen)


@dataclass(frozen=True)
class Distribution:
    """Distribution of one metric over a group of runs.

    Parameters
    ----------
    metric : str
        Column name.
    unit : str
        Unit of the values.
    worse : {"high", "low"}
        Direction in which the metric gets worse.
    n : int
        Runs in the group.
    n_finite : int
        Runs with a finite value (the statistics use these).
    mean, std, min, max, p50, p90, p95, p99 : float
        Statistics of the finite values (NaN if there are none); ``std`` is
        the population standard deviation, percentiles are linear.
    worst : float
        ``max`` or ``min`` according to ``worse``.
    worst_run, worst_case : str
        Run and plant case of the worst value.
    worst_seed : int
        Disturbance seed of the worst value.
    """

    metric: str
    unit: str
    worse: str
    n: int
    n_finite: int
    mean: float
    std: float
    min: float
    max: float
    p50: float
    p90: float
    p95: float
    p99: float
    worst: float
    worst_run: str
    worst_case: str
    worst_seed: int

    def statistic(self, name: str) -> float:
        """Value of statistic ``name`` (one of :data:`STATISTICS`)."""
        if name not in STATISTICS:
            raise SpecError(f"unknown statistic '{name}'; valid: {list(STATISTICS)}")
        return float(getattr(self, name))

    def to_dict(self) -> dict:
        """JSON-safe record (NaN as ``None``)."""
        out = {}
        for k in ("n", "n_finite", "mean", "std", "min", "max", "p50", "p90", "p95", "p99", "worst",
                  "worst_run", "worst_case", "worst_seed", "unit"):
            v = getattr(self, k)
            if isinstance(v, float):
                v = v if np.isfinite(v) else None
            out[k] = v
        return out


def _distribution(metric: str, values: np.ndarray, table: ResultTable, rows: np.ndarray) -> Distribution:
    info = metric_info(metric)
    x = values.astype(float)
    fin = np.isfinite(x)
    nan = float("nan")
    if not fin.any():
        return Distribution(metric, info.unit, info.worse, int(x.size), 0, nan, nan, nan, nan, nan, nan, nan, nan,
                            nan, "", "", -1)
    xf = x[fin]
    p50, p90, p95, p99 = (float(v) for v in np.percentile(xf, [50, 90, 95, 99]))
    # first occurrence of the worst value in canonical (run_id) order, so the answer is order independent
    idx = np.flatnonzero(fin)
    cand = idx[xf == (xf.max() if info.worse == "high" else xf.min())]
    rid = table["run_id"][rows[cand]].astype(str)
    j = rows[cand[int(np.argmin(rid))]]
    return Distribution(metric, info.unit, info.worse, int(x.size), int(fin.sum()), float(np.mean(xf)),
                        float(np.std(xf)), float(xf.min()), float(xf.max()), p50, p90, p95, p99,
                        float(xf.max() if info.worse == "high" else xf.min()), str(table["run_id"][j]),
                        str(table["case"][j]), int(table["seed"][j]))


def aggregate(table: ResultTable, metrics: Sequence[str] | None = None, by: str = "variant",
              order: Sequence[str] | None = None) -> dict[str, dict[str, Distribution]]:
    """Distribution of every metric per group (module doc).

    Parameters
    ----------
    table : ResultTable
        Campaign rows.
    metrics : sequence of str, optional
        Metric columns (default: all of ``table.metric_names``).
    by : str
        Grouping column (``"variant"``; ``"case"`` for per-plant statistics).
    order : sequence of str, optional
        Order of the groups (default: first appearance in run-id order);
        groups not in the table are left out.

    Returns
    -------
    dict
        ``{group: {metric: Distribution}}``, groups in ``order``, metrics in the order given;
        a metric absent from every row of a group is left out of it. The
        result depends only on the set of rows, not on their order.
    """
    table = table.sorted()
    metrics = tuple(metrics) if metrics is not None else table.metric_names
    out: dict[str, dict[str, Distribution]] = {}
    keys = table[by].astype(str)
    groups = table.groups(by)
    if order is not None:
        groups = [g for g in order if g in set(groups)]
    for g in groups:
        out[g] = {}
        for m in metrics:
            if m not in table.columns:
                continue
            rows = np.flatnonzero((keys == g) & table.present[m])
            if rows.size:
                out[g][m] = _distribution(m, table[m][rows], table, rows)
    return out


def worst_per_case(table: ResultTable, metric: str, by: str = "variant", order: Sequence[str] | None = None
                   ) -> dict[str, dict[str, float]]:
    """Worst value of ``metric`` over seeds, per group and plant case.

    Parameters
    ----------
    table : ResultTable
        Campaign rows.
    metric : str
        Metric column.
    by : str
        Grouping column.
    order : sequence of str, optional
        Order of the groups (as in :func:`aggregate`).

    Returns
    -------
    dict
        ``{group: {case: worst}}`` (NaN where no run of the pair has a value),
        cases in run-id order; groups without the metric are left out.
    """
    table = table.sorted()
    worse = metric_info(metric).worse
    x = table[metric].astype(float)
    g_col = table[by].astype(str)
    c_col = table["case"].astype(str)
    out: dict[str, dict[str, float]] = {}
    groups = table.groups(by)
    if order is not None:
        groups = [g for g in order if g in set(groups)]
    pres = table.present[metric]
    for g in groups:
        if not (pres & (g_col == g)).any():
            continue  # the group does not produce this metric
        out[g] = {}
        for c in table.select(g_col == g).groups("case"):
            v = x[(g_col == g) & (c_col == c) & pres]
            v = v[np.isfinite(v)]
            out[g][c] = float(np.nan if v.size == 0 else (v.max() if worse == "high" else v.min()))
    return out


@dataclass(frozen=True)
class LimitCheck:
    """One statistic of one variant checked against its limit.

    Parameters
    ----------
    variant, metric, statistic : str
        What was checked.
    value : float
        The statistic (NaN if no run had a value).
    max, min : float or None
        The limits (inclusive).
    passed : bool
        Within the limits, and every run of the variant had a value.
    note : str
        Why it failed (or empty).
    """

    variant: str
    metric: str
    statistic: str
    value: float
    max: float | None
    min: float | None
    passed: bool
    note: str = ""

    @property
    def limit_text(self) -> str:
        """``"<= x"``, ``">= y"`` or both."""
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        return " and ".join(parts)


def check_limits(aggregates: dict[str, dict[str, Distribution]], limits: Sequence) -> list[LimitCheck]:
    """Check statistics against limits.

    Parameters
    ----------
    aggregates : dict
        Output of :func:`aggregate` (by variant).
    limits : sequence
        Records with ``metric``, ``statistic``, ``max``, ``min`` and
        ``variants`` (empty: every variant), e.g.
        :class:`~designer.campaign.spec.LimitSpec`.

    Returns
    -------
    list of LimitCheck
        One per (limit, variant), in the order of ``limits`` then variants.

    Raises
    ------
    SpecError
        For a metric or a variant the campaign does not have.
    """
    out = []
    for i, lim in enumerate(limits):
        variants = tuple(lim.variants) or tuple(aggregates)
        for v in variants:
            if v not in aggregates:
                raise SpecError(f"limit on unknown variant '{v}'; variants: {list(aggregates)}",
                                key=f"campaign.limits[{i}].variants")
            if lim.metric not in aggregates[v]:
                import difflib

                near = difflib.get_close_matches(lim.metric, list(aggregates[v]), n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else ""
                raise SpecError(f"limit on unknown metric '{lim.metric}'{hint}; metrics: {list(aggregates[v])}",
                                key=f"campaign.limits[{i}].metric")
            d = aggregates[v][lim.metric]
            val = d.statistic(lim.statistic)
            note = ""
            ok = bool(np.isfinite(val))
            if d.n_finite < d.n:
                ok = False
                note = f"{d.n - d.n_finite} of {d.n} runs without a value (unstable loop)"
            if ok and lim.max is not None and not val <= lim.max:
                ok = False
            if ok and lim.min is not None and not val >= lim.min:
                ok = False
            out.append(LimitCheck(v, lim.metric, lim.statistic, val, lim.max, lim.min, ok, note))
    return out

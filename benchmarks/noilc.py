"""Benchmark of the NOILC update (issue 6): time and memory per trial against the trial length N.

Run from the repository root::

    python -m benchmarks.noilc                      # N = 500, 2000, 8000, 26400
    python -m benchmarks.noilc --sizes 500 2000 --dense-max 500 --json out.json

Every (solver, N) runs in its own subprocess (so that its peak resident memory
is its own and one solver's caches do not help another); numba kernels are
compiled (or loaded from the cache) by an untimed warm-up update on the same
data first. The case is :func:`benchmarks._standin.standin_case`: the STAND-IN
PID + notch loop (25 states + 1 step state) on the NSS Ver.1 double
integrator, a time-scaled spiral trial, limits on the current amplitude and
step and an error band, each binding.

Columns: ``setup`` builds the law (Riccati gains, cvxpy canonicalisation,
lifted matrices); ``update`` is one trial update (median of ``--repeat`` for
the unconstrained laws); ``cold``/``warm`` are the constrained update without
and with the previous trial's active set; ``dRSS`` is the growth of the
child's peak resident set over its state after the imports; ``py-peak`` the
tracemalloc peak of the timed part (numpy allocations; numba's own buffers are
not traced). ``rel.diff`` compares the update ``du`` with the reference of the
same N (dense numpy for the unconstrained laws, Clarabel + polish for the
constrained ones, else the interior point). ``KKT`` is the worst relative
KKT residual of the returned update (:class:`designer.synthesis.noilc.KktResiduals`).
Children run with one BLAS thread.

Targets (brief, not tests): unconstrained update <= 50 ms and constrained
update <= 2 s at N = 26 400 with a loop of order 20-40.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SOLVERS = ("riccati", "dense-numpy", "structured-auto", "structured-ipm", "dense-clarabel")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(fn):
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, dt, peak / 1e6


def _next_trial(case, up):
    out = case["model"].simulate(up.u_next)
    return case["y_d"] - out["y"], np.asarray(up.u_next), {"i": out["i"]}


def child(solver: str, n: int, repeat: int, outdir: str) -> dict:
    """Measure one solver at one N; saves ``du`` of trial 0 to ``outdir`` and returns the figures."""
    from benchmarks._standin import standin_case
    from designer.synthesis.noilc import (DenseNoilc, RiccatiNoilc, StructuredNoilc, dense_direct_update,
                                          lifted_qp, noilc_problem)

    case = standin_case(n)
    e0, u0, z0 = case["e0"], case["u0"], case["z0"]
    rss0 = _rss_mb()
    rec = {"solver": solver, "n": n, "n_states": int(case["model"].ss.n_states)}
    if solver in ("riccati", "dense-numpy"):
        prob = noilc_problem(case["model"], case["spec_free"])
        if solver == "riccati":
            RiccatiNoilc(prob).update(e0, u0)  # warm-up (numba)
            law, rec["setup_s"], _ = _timed(lambda: RiccatiNoilc(prob))
            rec["n_time_varying"] = law.n_time_varying
            run = lambda: law.update(e0, u0)  # noqa: E731
        else:
            lq, rec["setup_s"], _ = _timed(lambda: lifted_qp(prob))
            run = lambda: dense_direct_update(prob, e0, u0, lifted=lq)  # noqa: E731
            repeat = min(repeat, 2)
        times, peak = [], 0.0
        for _ in range(repeat):
            up, dt, pk = _timed(run)
            times.append(dt)
            peak = max(peak, pk)
        rec.update(update_s=float(np.median(times)), py_peak_mb=peak, kkt=up.kkt.worst)
    elif solver.startswith("structured"):
        prob = noilc_problem(case["model"], case["spec"], band_mask=case["mask"])
        method = "auto" if solver.endswith("auto") else "ipm"
        StructuredNoilc(prob, method=method).update(e0, u0, z0)  # warm-up (numba)
        law, rec["setup_s"], _ = _timed(lambda: StructuredNoilc(prob, method=method))
        up, rec["cold_s"], pk0 = _timed(lambda: law.update(e0, u0, z0))
        rec.update(cold_how=f"{up.solver.split('-', 1)[1]} {up.iterations}", n_active=dict(up.kkt.n_active),
                   kkt=up.kkt.worst)
        e1, u1, z1 = _next_trial(case, up)
        up1, rec["warm_s"], pk1 = _timed(lambda: law.update(e1, u1, z1))
        rec.update(warm_how=f"{up1.solver.split('-', 1)[1]} {up1.iterations}", py_peak_mb=max(pk0, pk1),
                   kkt=max(up.kkt.worst, up1.kkt.worst))
    else:
        # DenseNoilc defaults: Clarabel gap/feasibility tolerances 1e-10, then the dense active-set polish.
        prob = noilc_problem(case["model"], case["spec"], band_mask=case["mask"])
        law, rec["setup_s"], _ = _timed(lambda: DenseNoilc(prob, polish=True))
        up, rec["cold_s"], rec["py_peak_mb"] = _timed(lambda: law.update(e0, u0, z0))
        rec.update(cold_how=f"clarabel {up.iterations}{' +polish' if up.polished else ''}",
                   n_active=dict(up.kkt.n_active), kkt=up.kkt.worst, clarabel_s=law.last_clarabel_time_s)
        raw = law.last_raw_du
        rec["raw_vs_polished"] = float(np.linalg.norm(raw - up.du) / np.linalg.norm(up.du))
    rec["drss_mb"] = _rss_mb() - rss0
    np.save(os.path.join(outdir, f"{solver}_{n}.npy"), np.asarray(up.du))
    return rec


def _run_child(solver, n, repeat, outdir, timeout_s):
    cmd = [sys.executable, "-m", "benchmarks.noilc", "--child", solver, str(n), "--repeat", str(repeat),
           "--outdir", outdir]
    # One BLAS thread: the kernels are sequential, and threaded OpenBLAS on a shared 2-core machine
    # varied 300x (0.003-0.8 s for one 500 x 500 solve).
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    try:
        res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"solver": solver, "n": n, "error": f"timeout after {timeout_s} s"}
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not line:
        return {"solver": solver, "n": n, "error": (res.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(line[-1])


def _fmt_t(x):
    if x is None:
        return "-"
    return f"{x * 1e3:.1f} ms" if x < 1 else f"{x:.2f} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000, 26400])
    ap.add_argument("--dense-max", type=int, default=2000, help="largest N for the dense lifted solvers")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--timeout", type=float, default=900.0, help="per-child time limit [s]")
    ap.add_argument("--json", type=str, default=None, help="write the records to this file")
    ap.add_argument("--child", nargs=2, metavar=("SOLVER", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--outdir", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]), args.repeat, args.outdir)))
        return 0

    load0 = os.getloadavg()
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            for solver in SOLVERS:
                if solver.startswith("dense") and n > args.dense_max:
                    continue
                print(f"  running {solver:16s} N = {n} ...", file=sys.stderr, flush=True)
                recs.append(_run_child(solver, n, args.repeat, tmp, args.timeout))
        du = {(r["solver"], r["n"]): np.load(os.path.join(tmp, f"{r['solver']}_{r['n']}.npy"))
              for r in recs if "error" not in r}
    for r in recs:
        if "error" in r:
            continue
        n = r["n"]
        ref = ("dense-numpy" if r["solver"] in ("riccati", "dense-numpy")
               else "dense-clarabel" if ("dense-clarabel", n) in du else "structured-ipm")
        if ref != r["solver"] and (ref, n) in du:
            a, b = du[(r["solver"], n)], du[(ref, n)]
            r["rel_diff"] = float(np.linalg.norm(a - b) / np.linalg.norm(b))
            r["rel_to"] = ref
    load1 = os.getloadavg()

    print(f"\nNOILC per-trial update, stand-in loop (order {recs[0].get('n_states', '?')} + step state), "
          f"load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores\n")
    hdr = (f"{'N':>6} {'solver':16} {'setup':>10} {'update/cold':>12} {'warm':>10} {'how (cold | warm)':>28} "
           f"{'dRSS':>9} {'py-peak':>9} {'KKT':>8} {'rel.diff':>9}  active")
    print(hdr)
    print("-" * len(hdr))
    for r in recs:
        if "error" in r:
            print(f"{r['n']:>6} {r['solver']:16} ERROR {r['error']}")
            continue
        if "clarabel_s" in r:
            r["note"] = (f"Clarabel {_fmt_t(r['clarabel_s'])} of it; raw Clarabel du differs from the polished "
                         f"optimum by {r['raw_vs_polished']:.1e}")
        upd = r.get("update_s", r.get("cold_s"))
        how = (f"{r.get('cold_how', '')} | {r.get('warm_how', '')}" if "cold_how" in r
               else f"{r.get('n_time_varying', '')} time-varying gains" if "n_time_varying" in r else "")
        act = r.get("n_active", "")
        act = " ".join(f"{k}={v}" for k, v in act.items()) if act else ""
        rd = f"{r['rel_diff']:.1e}" if "rel_diff" in r else "-"
        print(f"{r['n']:>6} {r['solver']:16} {_fmt_t(r.get('setup_s')):>10} {_fmt_t(upd):>12} "
              f"{_fmt_t(r.get('warm_s')):>10} {how:>28} {r['drss_mb']:>7.0f}MB {r['py_peak_mb']:>7.0f}MB "
              f"{r['kkt']:>8.0e} {rd:>9}  {act}")
        if "note" in r:
            print(f"{'':>24}({r['note']})")
    # Ratios at each N.
    print("\nratios (same N):")
    by = {(r["solver"], r["n"]): r for r in recs if "error" not in r}
    for n in args.sizes:
        parts = []
        ric, dn = by.get(("riccati", n)), by.get(("dense-numpy", n))
        if ric and dn:
            parts.append(f"dense-numpy / riccati = {dn['update_s'] / ric['update_s']:.0f}x")
        sa, si, dc = by.get(("structured-auto", n)), by.get(("structured-ipm", n)), by.get(("dense-clarabel", n))
        if dc and sa:
            parts.append(f"clarabel / structured-auto(cold) = {dc['cold_s'] / sa['cold_s']:.0f}x")
        if dc and si:
            parts.append(f"clarabel / structured-ipm = {dc['cold_s'] / si['cold_s']:.0f}x")
        if sa and si:
            parts.append(f"ipm / auto(cold) = {si['cold_s'] / sa['cold_s']:.1f}x")
        print(f"  N = {n:>5}: " + ("; ".join(parts) if parts else "-"))
    full = max(args.sizes)
    ric, sa, si = by.get(("riccati", full)), by.get(("structured-auto", full)), by.get(("structured-ipm", full))
    print(f"\ntargets at N = {full}: unconstrained {_fmt_t(ric['update_s']) if ric else '-'} (<= 50 ms); "
          f"constrained auto cold {_fmt_t(sa['cold_s']) if sa else '-'}, warm {_fmt_t(sa['warm_s']) if sa else '-'}, "
          f"ipm {_fmt_t(si['cold_s']) if si else '-'} (<= 2 s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"load_average": [load0, load1], "records": recs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

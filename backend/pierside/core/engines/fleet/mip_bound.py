"""The assignment relaxation's CP-SAT model solved again by SCIP, for a better proven bound.

CP-SAT finds good assignments quickly but proves little on this min-max MIP beyond 20 tasks:
at 50 tasks x 5 vehicles its best objective bound after 20 s was 4547 s against 5097 s that
SCIP (OR-Tools' bundled branch-and-cut, through `pywraplp`) proved in 10 s on the same model.
So the relaxation is built once, as a CP-SAT model (`bound.assignment_bound`), and its proto is
translated here: only the constraint kinds that model uses (linear, exactly-one, implications);
anything else is refused and the caller keeps CP-SAT's answer.

SCIP works in floating point: its dual bound is lowered by its tolerances' worth (relative 1e-6,
plus one unit of the objective, 1/100 s) so that it stays a bound on the integer optimum. The
solve releases the GIL (the search beside it keeps its core) and stops on `stop` within ~10 ms.
"""

from __future__ import annotations

import math
import threading
from typing import Any

SAFETY_UNITS = 1.0  # objective units (1/100 s) taken off SCIP's dual bound for its tolerances
REL_TOL = 1e-6


def scip_available() -> bool:
    try:
        from ortools.linear_solver import pywraplp
    except Exception:  # noqa: BLE001
        return False
    return pywraplp.Solver.CreateSolver("SCIP") is not None


def solve_bound(
    proto: Any, time_limit_s: float, stop: threading.Event | None = None, skip: set[int] | frozenset[int] = frozenset()
) -> tuple[str, float]:
    """(status, proven lower bound on the minimised objective) of a CP-SAT model proto, by SCIP.

    Status "OPTIMAL" (closed), "FEASIBLE" (bound at the time limit or stop), "INFEASIBLE" or
    "UNKNOWN" / "UNSUPPORTED: ..." with a bound of 0 (nothing proven). The constraints whose
    indices are in `skip` are left out: a relaxation of the model, so its bound is one of the
    model's too (valid, perhaps weaker); that is worth it when they slow SCIP down more than
    they tighten it.
    """
    from ortools.linear_solver import pywraplp

    solver = pywraplp.Solver.CreateSolver("SCIP")
    if solver is None:
        return "UNSUPPORTED: no SCIP", 0.0
    xs = []
    for i, var in enumerate(proto.variables):
        dom = list(var.domain)  # the proto's repeated field: index it only as a list
        lo, hi = dom[0], dom[-1]
        xs.append(solver.IntVar(lo, hi, f"v{i}") if (lo, hi) == (0, 1) else solver.NumVar(lo, hi, f"v{i}"))

    def lit(ref: int) -> Any:
        return xs[ref] if ref >= 0 else 1 - xs[-ref - 1]

    for i, c in enumerate(proto.constraints):
        if i in skip:
            continue
        if c.has_linear():
            if list(c.enforcement_literal):
                return "UNSUPPORTED: enforced linear", 0.0
            expr = solver.Sum([co * xs[v] for v, co in zip(c.linear.vars, c.linear.coeffs, strict=True)])
            dom = list(c.linear.domain)
            if len(dom) != 2:
                return "UNSUPPORTED: linear domain with holes", 0.0
            lo, hi = dom
            if lo > -(2**62):
                solver.Add(expr >= lo)
            if hi < 2**62:
                solver.Add(expr <= hi)
        elif c.has_exactly_one():
            solver.Add(solver.Sum([lit(r) for r in c.exactly_one.literals]) == 1)
        elif c.has_bool_and():
            for a in c.enforcement_literal:
                for b in c.bool_and.literals:
                    solver.Add(lit(b) >= lit(a))
        else:
            return "UNSUPPORTED: constraint kind", 0.0
    obj = proto.objective
    solver.Minimize(solver.Sum([co * xs[v] for v, co in zip(obj.vars, obj.coeffs, strict=True)]))
    solver.SetTimeLimit(max(20, int(time_limit_s * 1000)))
    done = threading.Event()
    if stop is not None:

        def watch() -> None:
            while not done.wait(0.01):
                if stop.is_set():
                    solver.InterruptSolve()
                    return

        threading.Thread(target=watch, daemon=True, name="scip-stop").start()
    try:
        status = solver.Solve()
    finally:
        done.set()
    if status == pywraplp.Solver.INFEASIBLE:
        return "INFEASIBLE", math.inf
    if status not in (pywraplp.Solver.OPTIMAL, pywraplp.Solver.FEASIBLE):
        return "UNKNOWN", 0.0
    bnd = float(solver.Objective().BestBound())
    if not math.isfinite(bnd):
        return "UNKNOWN", 0.0
    bnd = bnd - REL_TOL * abs(bnd) - SAFETY_UNITS
    return ("OPTIMAL" if status == pywraplp.Solver.OPTIMAL else "FEASIBLE"), max(0.0, bnd)

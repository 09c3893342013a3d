"""Solve a MathematicalProgram with SNOPT or IPOPT and report a failure as :class:`InfeasibleError`.

The patient's and the robot's programs share this: the solver and its options, Drake's own
warnings kept off stderr (a failure is reported once, by the error), ``is_success()`` checked,
and the names of the violated constraints (their ``set_description``) in the error.
"""

from __future__ import annotations

import logging

from pydrake.solvers import IpoptSolver, MathematicalProgram, MathematicalProgramResult, SnoptSolver, SolverOptions

from fallplan.errors import InfeasibleError

SOLVERS = {"snopt": SnoptSolver, "ipopt": IpoptSolver}
#: Constraints violated by more than this count as infeasible in a failure report.
REPORT_TOLERANCE = 1e-4


def solve(
    program: MathematicalProgram, solver: str = "snopt", options: dict | None = None
) -> MathematicalProgramResult:
    """Solve ``program`` from its initial guess with ``solver`` ("snopt" or "ipopt") and ``options``.

    Raises
    ------
    InfeasibleError
        When the solver is not part of this Drake build.
    """
    if solver not in SOLVERS:
        raise InfeasibleError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}", solver=solver)
    instance = SOLVERS[solver]()
    if not instance.available():
        raise InfeasibleError(f"solver {solver} is not available in this Drake build", solver=solver)
    solver_options = SolverOptions()
    for name, value in (options or {}).items():
        solver_options.SetOption(instance.id(), name, value)
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.ERROR)
    try:
        return instance.Solve(program, solver_options=solver_options)
    finally:
        drake_logger.setLevel(level)


def feasible_iterate(program: MathematicalProgram, result: MathematicalProgramResult, tol: float = 1e-6) -> bool:
    """The solver stopped at its iteration limit on a point that satisfies every constraint."""
    return result.get_solution_result().name == "kIterationLimit" and not result.GetInfeasibleConstraintNames(
        program, tol=tol
    )


def failure(program: MathematicalProgram, result: MathematicalProgramResult, what: str, solver: str) -> InfeasibleError:
    """An :class:`InfeasibleError` for a failed solve: ``what``, the status and the violated constraints."""
    names = sorted(set(result.GetInfeasibleConstraintNames(program, tol=REPORT_TOLERANCE)))
    status = result.get_solution_result().name
    prefix = f"{what}: " if what else ""
    return InfeasibleError(
        f"{prefix}{solver} failed ({status}); infeasible constraints: {', '.join(names[:8]) or 'none reported'}",
        solver=solver,
        status=status,
        infeasible_constraints=names,
    )

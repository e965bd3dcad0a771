"""What thrust_nmpc knows about IPOPT, for the three paths that run it (``cyipopt``, ``ipopt``,
``casadi_ipopt``; :mod:`..registry`): its return codes and names as normalised statuses
(:mod:`..result`), and the check of user options.

**Options** are set one by one on a throwaway ``cyipopt.Problem`` (one variable, no constraint), so
that IPOPT itself checks the name, the type and the range or the list of valid settings; its own
words (printed on its console, captured here) are put in the message.  A whole number given to a
real-valued option (``tol=1``) is passed as a float, a whole-valued float given to an integer
option (``max_iter=1e3``) as an int.  IPOPT's integer options are C ints: a larger integer is a
:class:`~thrust_nmpc.errors.ParameterError` naming the option and the range, never an
``OverflowError``.  For ``casadi_ipopt`` the options are also given to a tiny CasADi NLP (CasADi's
IPOPT build checks them when the solver is created).  A ``fatrop.NAME`` option given to IPOPT is
an error (it would otherwise be ignored).
"""

from __future__ import annotations

from ...checks import integer
from ...errors import ParameterError
from .options import C_INT, FATROP_PREFIX, captured_stdout, casadi_probe, scalar_option

__all__ = ["RETURN_CODES", "RETURN_NAMES", "ipopt_status", "status_from_name", "check_options",
           "check_casadi_options"]

#: IPOPT's ApplicationReturnStatus codes -> normalised status
RETURN_CODES = {
    0: "optimal", 1: "acceptable", 2: "infeasible", 3: "numerical_error", 4: "diverging", 5: "stopped",
    6: "acceptable", -1: "max_iterations", -2: "restoration_failed", -3: "numerical_error",
    -4: "max_time", -5: "max_time", -10: "error", -11: "error", -12: "invalid_option",
    -13: "numerical_error", -100: "error", -101: "error", -102: "error", -199: "error",
}

#: IPOPT's return-status names (as CasADi reports them, for IPOPT and for its sqpmethod) ->
#: normalised status
RETURN_NAMES = {
    "Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible", "Search_Direction_Becomes_Too_Small": "numerical_error",
    "Diverging_Iterates": "diverging", "User_Requested_Stop": "stopped", "Feasible_Point_Found": "acceptable",
    "Maximum_Iterations_Exceeded": "max_iterations", "Restoration_Failed": "restoration_failed",
    "Error_In_Step_Computation": "numerical_error", "Maximum_CpuTime_Exceeded": "max_time",
    "Maximum_WallTime_Exceeded": "max_time", "Not_Enough_Degrees_Of_Freedom": "error",
    "Invalid_Problem_Definition": "error", "Invalid_Option": "invalid_option",
    "Invalid_Number_Detected": "numerical_error", "Unrecoverable_Exception": "error",
    "NonIpopt_Exception_Thrown": "error", "Insufficient_Memory": "error", "Internal_Error": "error",
}


def ipopt_status(code) -> str:
    """Normalised status of an IPOPT return code (an unknown code is an error)."""
    try:
        return RETURN_CODES.get(int(code), "error")
    except (TypeError, ValueError):
        return "error"


def status_from_name(name: str, success_flag: bool | None = None) -> str:
    """Normalised status of a return-status name (IPOPT's names, which CasADi's sqpmethod reuses).
    Unknown names count as "optimal" only when ``success_flag`` is True."""
    if name in RETURN_NAMES:
        return RETURN_NAMES[name]
    low = name.lower()
    if "acceptable" in low:
        return "acceptable"
    if "infeasib" in low:
        return "infeasible"
    if "max" in low and "iter" in low:
        return "max_iterations"
    if success_flag:
        return "optimal"
    return "error"


# ---------------------------------------------------------------- options
class _Tiny:
    """min x² (the throwaway problem options are set on)."""

    def objective(self, x):
        return float(x[0] ** 2)

    def gradient(self, x):
        return 2 * x


def _words(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return ("; ".join(lines))[:500]


def _candidates(name: str, value) -> list:
    """The values to try for one option: as given, and as the other numeric type when that makes
    sense (module doc); integers only inside IPOPT's C int."""
    out = []
    fits = lambda v: C_INT[0] <= v <= C_INT[1]  # noqa: E731
    if isinstance(value, int):
        if fits(value):
            out.append(value)
        out.append(float(value))                      # tol=1: a Number option given a whole number
    elif isinstance(value, float) and value.is_integer():
        out.append(value)
        if fits(value):
            out.append(int(value))                    # max_iter=1e3
    else:
        out.append(value)
    return out


def check_options(options: dict, solver: str = "cyipopt") -> dict:
    """``options`` checked by IPOPT and converted to the types it wants (module doc)."""
    try:
        import cyipopt
    except ImportError:                      # pragma: no cover - the availability check says how to get it
        return dict(options)
    out = {}
    for name, value in options.items():
        if name.startswith(FATROP_PREFIX):
            raise ParameterError(f"solver option {name!r} is a fatrop option ({FATROP_PREFIX}NAME), but the solver "
                                 f"is {solver!r} (IPOPT): give IPOPT's option name, or --solver casadi_fatrop")
        value = scalar_option(name, value, solver)
        words, wanted_int = "", False
        for cand in _candidates(name, value):
            prob = cyipopt.Problem(n=1, m=0, problem_obj=_Tiny(), lb=[-1e20], ub=[1e20], cl=[], cu=[])
            try:
                with captured_stdout() as text:
                    prob.add_option(name, cand)
            except TypeError:
                words = _words(text[0] if text else "") or words
                wanted_int = wanted_int or "Integer" in words
                continue
            out[name] = cand
            break
        else:
            if wanted_int and isinstance(value, (int, float)) and float(value).is_integer():
                try:
                    integer(f"solver option {name}", int(value), low=C_INT[0], high=C_INT[1])
                except ParameterError as exc:
                    raise ParameterError(f"{exc} (IPOPT's integer options are C ints)") from None
            raise ParameterError(f"solver option {name}={value!r} is rejected by IPOPT"
                                 + (f": {words}" if words else ""))
    return out


def check_casadi_options(options: dict) -> dict:
    """``casadi_ipopt``'s options: IPOPT's check, then a tiny CasADi NLP with them."""
    out = check_options(options, "casadi_ipopt")
    casadi_probe("ipopt", out)
    return out

"""What thrust_nmpc knows about fatrop (through CasADi, ``casadi_fatrop``): its return flags as
normalised statuses (:mod:`..result`), and the check of user options.

**Options** are written ``fatrop.NAME``; each is tried on a tiny CasADi fatrop problem, because
CasADi checks fatrop's option names and types only when the solver is called.  fatrop does not
check ranges (``fatrop.tol=-1`` makes every solve fail, reported as such); its integers are C ints
(a larger one is a :class:`~thrust_nmpc.errors.ParameterError`).  A name without the prefix is an
error (an IPOPT option given to fatrop would otherwise be ignored).
"""

from __future__ import annotations

from ...checks import integer
from ...errors import ParameterError
from .options import C_INT, FATROP_PREFIX, casadi_probe, scalar_option

__all__ = ["RETURN_FLAGS", "fatrop_status", "status_of_flag", "check_options"]

#: fatrop's IpSolverReturnFlag (its C++ ``enum class``, in order) -> (name, normalised status).  fatrop's
#: own acceptable point is not the success rule's acceptable level (IPOPT's, tightened): a failure.
RETURN_FLAGS = {
    0: ("Success", "optimal"), 1: ("MaxIterExceeded", "max_iterations"), 2: ("StopAtTinyStep", "numerical_error"),
    3: ("StopAtAcceptablePoint", "error"), 4: ("LocalInfeasibility", "infeasible"),
    5: ("FeasiblePointFound", "restoration_failed"), 6: ("DivergingIterates", "diverging"),
    7: ("ErrorInStepComputation", "numerical_error"), 8: ("InvalidOption", "invalid_option"),
    9: ("InternalError", "error"), 10: ("Unknown", "error"),
}


def fatrop_status(code) -> tuple[str, str]:
    """(fatrop's name of its return flag, normalised status); an unknown flag is an error."""
    try:
        return RETURN_FLAGS[int(code)]
    except (KeyError, TypeError, ValueError):
        return (f"return flag {code!r}", "error")


def check_options(options: dict) -> dict:
    """``options`` (``fatrop.NAME``) checked by a tiny CasADi fatrop problem (module doc)."""
    plain = {}
    for name, value in options.items():
        if not name.startswith(FATROP_PREFIX) or len(name) == len(FATROP_PREFIX):
            raise ParameterError(f"solver option {name!r} is not a fatrop option: with casadi_fatrop, options are "
                                 f"written {FATROP_PREFIX}NAME (e.g. {FATROP_PREFIX}tol=1e-10)")
        value = scalar_option(name, value, "fatrop")
        if isinstance(value, int):
            integer(f"solver option {name}", value, low=C_INT[0], high=C_INT[1])
        plain[name[len(FATROP_PREFIX):]] = value
    for name, value in plain.items():
        if isinstance(value, float) and not value.is_integer():
            try:                                   # does fatrop want an integer here?
                casadi_probe("fatrop", {name: "?"}, call=True)
            except ParameterError as exc:
                if "is_int()" in str(exc):
                    raise ParameterError(f"solver option {FATROP_PREFIX}{name}={value!r} must be an integer") from None
    casadi_probe("fatrop", plain, call=True, prefix=FATROP_PREFIX)
    return {FATROP_PREFIX + k: v for k, v in plain.items()}


def status_of_flag(code) -> str:
    """The normalised status of a fatrop return flag (:func:`fatrop_status`)."""
    return fatrop_status(code)[1]

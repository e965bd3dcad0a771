"""The options of the SQP paths (``casadi_sqp``, ``casadi_sqp_rti``), checked before a run.

``solver_options`` keys: ``hessian`` (:data:`HESSIANS`), ``tol_compl``, ``rti.max_defect``,
``direct``, ``direct.max_qp``, ``direct.hot_iter_max`` (thrust_nmpc's own), sqpmethod's options as
``sqp.NAME`` (e.g. ``sqp.max_iter``, ``sqp.tol_du``) and HPIPM's as ``hpipm.NAME`` (e.g.
``hpipm.mode``, ``hpipm.iter_max``, ``hpipm.res_g_max``, ``hpipm.inf``; the direct SQP takes those
that HPIPM's own ``d_ocp_qp_ipm_arg_set`` knows, ``hpipm.inf`` and CasADi-only ones such as
``hpipm.itref_corr_max`` apply to sqpmethod's QPs alone); defaults:
:func:`~thrust_nmpc.nmpc.defaults.sqp_defaults`.  thrust_nmpc's own options are checked here, the
names and types of sqpmethod's and HPIPM's by a tiny CasADi SQP built with them; integers are
range-checked (HPIPM's are C ints, sqpmethod's int64), so that nothing wraps around silently.
"""

from __future__ import annotations

from ...checks import choice, flag, integer, number
from ...errors import ParameterError
from ..defaults import sqp_defaults
from .hpipm import DOUBLE_OPTIONS, INT_OPTIONS, IPM_MODES
from .options import C_INT, INT64, casadi_error, captured_stdout, scalar_option

__all__ = ["HESSIANS", "CONVEXIFY", "split_options", "check_options"]

#: the Hessians of the SQP paths (docs/solvers.md, "Hessian")
HESSIANS = ("exact", "convexified", "gauss-newton")
#: CasADi's convexification of the regularised Hessian
CONVEXIFY = {"convexify_strategy": "eigen-clip", "convexify_margin": 1e-7}
#: thrust_nmpc's own options
OWN = ("hessian", "tol_compl", "rti.max_defect", "direct", "direct.max_qp", "direct.hot_iter_max")
#: HPIPM's integer options (its own and CasADi's interface's)
_HPIPM_INTS = INT_OPTIONS | {"iter_max", "itref_pred_max", "itref_corr_max"}
#: CasADi's names of HPIPM's exit tolerances are doubles as well
_HPIPM_DOUBLES = DOUBLE_OPTIONS | {"res_g_max", "res_b_max", "res_d_max", "res_m_max", "inf"}


def split_options(options: dict) -> tuple[dict, dict, dict]:
    """(sqpmethod options, HPIPM options, thrust_nmpc's own) of a ``solver_options`` mapping, each
    over its defaults; a key of none of them, or a bad value of thrust_nmpc's own, is a
    :class:`ParameterError` (module doc)."""
    sqp, hp, own = {}, {}, {}
    for k, v in {**sqp_defaults(), **options}.items():
        if k.startswith("sqp.") and len(k) > 4:
            sqp[k[4:]] = v
        elif k.startswith("hpipm.") and len(k) > 6:
            hp[k[6:]] = v
        elif k in OWN:
            own[k] = v
        else:
            raise ParameterError(f"solver_options key {k!r} is not an option of the SQP paths: use sqp.NAME "
                                 f"(sqpmethod), hpipm.NAME (HPIPM), or one of {', '.join(OWN)}")
    own["hessian"] = choice("solver_options hessian", own["hessian"], HESSIANS)
    for key in ("tol_compl", "rti.max_defect"):
        own[key] = number(f"solver_options {key}", own[key], low=0.0, low_open=True)
    own["direct"] = flag("solver_options direct", own["direct"])
    for key in ("direct.max_qp", "direct.hot_iter_max"):
        own[key] = integer(f"solver_options {key}", own[key], low=1, high=C_INT[1])
    for name, value in sqp.items():
        if isinstance(value, bool):               # sqpmethod's switches (print_header, ...)
            continue
        scalar_option(f"sqp.{name}", value, "sqpmethod")
        if isinstance(value, int):
            integer(f"solver option sqp.{name}", value, low=INT64[0], high=INT64[1])
    for name, value in hp.items():
        if name == "mode":
            hp[name] = choice("solver option hpipm.mode", value, tuple(IPM_MODES))
        elif name in _HPIPM_INTS:
            hp[name] = integer(f"solver option hpipm.{name}", value, low=C_INT[0], high=C_INT[1])
        elif name in _HPIPM_DOUBLES:
            hp[name] = number(f"solver option hpipm.{name}", value)
        else:
            scalar_option(f"hpipm.{name}", value, "HPIPM")
    if hp["inf"] <= 0:
        raise ParameterError(f"solver option hpipm.inf={hp['inf']!r} must be > 0")
    return sqp, hp, own


def _probe(sqp: dict, hpipm: dict) -> None:
    """A tiny SQP (one stage, one input, one state) built and solved by CasADi's sqpmethod and its
    HPIPM interface with these options: CasADi names the option it does not take."""
    try:
        import casadi as ca
    except ImportError:                       # the availability check says how to get it
        return
    w = ca.SX.sym("w", 2)
    nlp = {"x": w, "f": ca.sumsqr(w), "g": w[1] - w[0]}

    def attempt(s, h):
        h = dict(h)
        qp = {"N": 1, "nx": [0, 1], "nu": [1, 0], "ng": [0, 0], "inf": float(h.pop("inf", 1e4)), "hpipm": h,
              "print_problem": False, "print_time": False, "error_on_fail": False}
        quiet = {"print_header": False, "print_iteration": False, "print_status": False, "print_time": False}
        with captured_stdout():
            S = ca.nlpsol("probe", "sqpmethod", nlp, {**quiet, **s, "qpsol": "hpipm", "qpsol_options": qp,
                                                      "error_on_fail": False})
            S(x0=[1.0, 1.0], lbg=0.0, ubg=0.0)

    try:
        attempt(sqp, hpipm)
        return
    except RuntimeError:
        pass
    for prefix, opts in (("sqp.", sqp), ("hpipm.", hpipm)):
        for name, value in opts.items():
            try:
                attempt({name: value} if prefix == "sqp." else {}, {name: value} if prefix == "hpipm." else {})
            except RuntimeError as exc:
                raise ParameterError(f"solver option {prefix}{name}={value!r} is rejected by CasADi's "
                                     f"{'sqpmethod' if prefix == 'sqp.' else 'HPIPM interface'}: "
                                     f"{casadi_error(exc)}") from None
    raise ParameterError(f"solver options sqp.*={sqp!r}, hpipm.*={hpipm!r} are rejected together by CasADi")


def check_options(options: dict) -> dict:
    """The SQP paths' ``options`` checked (module doc), as given (the backends split them)."""
    sqp, hp, _ = split_options(options)
    user = lambda d, prefix: {k: v for k, v in d.items() if f"{prefix}{k}" in options}  # noqa: E731
    _probe(user(sqp, "sqp."), user(hp, "hpipm."))
    return dict(options)

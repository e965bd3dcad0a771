"""HPIPM's OCP QP interior-point solver called directly (ctypes), with a persistent workspace.

Why: CasADi 3.8's ``conic("hpipm")`` allocates and creates HPIPM's dimensions, QP, solution,
options and IPM workspace on every call (tens of microseconds for the NMPC QPs here, a third of
a warm QP solve), bounds every variable (an infinite bound by a finite stand-in, CasADi's
``inf``) and gives HPIPM's ``iter_max`` / residual options only.  This module creates all of
HPIPM's structures once, for the stage dimensions of one NMPC problem, bounds only the variables
that have a bound (a one-sided bound or constraint row gets HPIPM's mask on its missing side), and
then a solve is two calls into HPIPM (``d_ocp_qp_set_all``, ``d_ocp_qp_ipm_solve``) on numpy arrays
bound once.  The solution is read — and a **hot start** written — in place, through a numpy view of
the solution's memory (:attr:`OcpQP.flat`, :meth:`OcpQP.index`): HPIPM's hot start
(``warm_start = 3``) begins its interior-point iterations at the primal-dual point and slacks found
there, which for the QPs of a converging SQP, started from the current multipliers, takes one or
two iterations instead of four to eight from its own initial point (measured on Scenarios 1 and 3).

HPIPM is the library CasADi ships (``libhpipm.so`` next to CasADi's own libraries, with its C
headers in CasADi's ``include`` directory, which this binding follows): no other installation.

The QP (HPIPM's form; stage k = 0..N, ``ux_k = [u_k; x_k]``)::

    min  Σ_k ½ u_kᵀR_k u_k + u_kᵀS_k x_k + ½ x_kᵀQ_k x_k + r_kᵀu_k + q_kᵀx_k
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k                    k = 0..N-1   (multiplier π_k)
         lbu_k ≤ u_k[idxbu_k] ≤ ubu_k,  lbx_k ≤ x_k[idxbx_k] ≤ ubx_k        (λ_lb, λ_ub ≥ 0)
         lg_k ≤ C_k x_k + D_k u_k ≤ ug_k                                     (λ_lg, λ_ug ≥ 0)

with the stationarity of its Lagrangian ``H ux + g + [B A]ᵀπ_k − [0; π_{k−1}] + (λ_ub − λ_lb)`` on
the bounded entries ``+ [D C]ᵀ(λ_ug − λ_lg) = 0``.  Matrices are dense, column-major, one block per
stage, the blocks of a field concatenated in one array (:attr:`OcpQP.sizes` gives their sizes).
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

import numpy as np

#: QP fields read by ``d_ocp_qp_set_all``, in its argument order, and the size of stage k's block
#: as a function of the stage dimensions (nx, nu, nbx, nbu, ng, nx of stage k+1)
QP_FIELDS = {
    "A": lambda nx, nu, nbx, nbu, ng, nx1: nx1 * nx, "B": lambda nx, nu, nbx, nbu, ng, nx1: nx1 * nu,
    "b": lambda nx, nu, nbx, nbu, ng, nx1: nx1, "Q": lambda nx, nu, nbx, nbu, ng, nx1: nx * nx,
    "S": lambda nx, nu, nbx, nbu, ng, nx1: nu * nx, "R": lambda nx, nu, nbx, nbu, ng, nx1: nu * nu,
    "q": lambda nx, nu, nbx, nbu, ng, nx1: nx, "r": lambda nx, nu, nbx, nbu, ng, nx1: nu,
    "lbx": lambda nx, nu, nbx, nbu, ng, nx1: nbx, "ubx": lambda nx, nu, nbx, nbu, ng, nx1: nbx,
    "lbu": lambda nx, nu, nbx, nbu, ng, nx1: nbu, "ubu": lambda nx, nu, nbx, nbu, ng, nx1: nbu,
    "C": lambda nx, nu, nbx, nbu, ng, nx1: ng * nx, "D": lambda nx, nu, nbx, nbu, ng, nx1: ng * nu,
    "lg": lambda nx, nu, nbx, nbu, ng, nx1: ng, "ug": lambda nx, nu, nbx, nbu, ng, nx1: ng,
}
#: solution fields read by ``d_ocp_qp_sol_get_all`` (u, x, π, λ_lb, λ_ub, λ_lg, λ_ug)
SOL_FIELDS = {
    "u": lambda nx, nu, nb, ng, nx1: nu, "x": lambda nx, nu, nb, ng, nx1: nx, "pi": lambda nx, nu, nb, ng, nx1: nx1,
    "lam_lb": lambda nx, nu, nb, ng, nx1: nb, "lam_ub": lambda nx, nu, nb, ng, nx1: nb,
    "lam_lg": lambda nx, nu, nb, ng, nx1: ng, "lam_ug": lambda nx, nu, nb, ng, nx1: ng,
}
#: HPIPM's interior-point modes (``enum hpipm_mode``; the option ``hpipm.mode``)
IPM_MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
#: HPIPM's return status (``enum hpipm_status``: success, max_iter, min_step, nan_sol, incons_eq)
#: -> normalised status (:mod:`..result`)
RETURN_STATUS = {0: "optimal", 1: "max_iterations", 2: "numerical_error", 3: "numerical_error", 4: "infeasible"}
#: IPM options of ``d_ocp_qp_ipm_arg_set``: integer ones (the others are doubles)
INT_OPTIONS = {"iter_max", "warm_start", "pred_corr", "cond_pred_corr", "ric_alg", "comp_dual_sol_eq",
               "comp_res_exit", "comp_res_pred", "split_step", "var_init_scheme", "t_lam_min", "t0_init",
               "update_fact_exit"}
DOUBLE_OPTIONS = {"alpha_min", "mu0", "tol_stat", "tol_eq", "tol_ineq", "tol_comp", "tol_dual_gap", "reg_prim",
                  "lam_min", "t_min", "tau_min", "lam0_min", "t0_min"}
#: CasADi's names of HPIPM's exit tolerances (the ``hpipm.NAME`` options of the SQP paths)
CASADI_NAMES = {"res_g_max": "tol_stat", "res_b_max": "tol_eq", "res_d_max": "tol_ineq", "res_m_max": "tol_comp"}

_LIB = None


def hpipm_status(code) -> str:
    """Normalised status of an HPIPM return code (2: minimum step length, 3: NaN in the iterates,
    4: inconsistent equalities); an unknown code is an error."""
    try:
        return RETURN_STATUS.get(int(code), "error")
    except (TypeError, ValueError):
        return "error"


class _DVec(ctypes.Structure):
    """BLASFEO's ``struct blasfeo_dvec`` (CasADi's BLASFEO is built with LA_HIGH_PERFORMANCE)."""
    _fields_ = [("mem", ctypes.c_void_p), ("pa", ctypes.c_void_p), ("m", ctypes.c_int), ("pm", ctypes.c_int),
                ("memsize", ctypes.c_int)]


class _Sol(ctypes.Structure):
    """The head of HPIPM's ``struct d_ocp_qp_sol``."""
    _fields_ = [("dim", ctypes.c_void_p), ("ux", ctypes.POINTER(_DVec)), ("pi", ctypes.POINTER(_DVec)),
                ("lam", ctypes.POINTER(_DVec)), ("t", ctypes.POINTER(_DVec))]


def library() -> ctypes.CDLL:
    """CasADi's ``libhpipm.so``, loaded once (its BLASFEO is found next to it)."""
    global _LIB
    if _LIB is None:
        import casadi
        path = os.path.join(os.path.dirname(casadi.__file__), "libhpipm.so")
        if not os.path.exists(path):
            raise ImportError(f"HPIPM is not in this CasADi installation ({path} is missing)")
        lib = ctypes.CDLL(path)
        vp, i, ci = ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_int)
        for name in ("d_ocp_qp_dim_strsize", "d_ocp_qp_strsize", "d_ocp_qp_sol_strsize", "d_ocp_qp_ipm_arg_strsize",
                     "d_ocp_qp_ipm_ws_strsize"):
            getattr(lib, name).restype, getattr(lib, name).argtypes = ctypes.c_size_t, []
        lib.d_ocp_qp_dim_memsize.restype, lib.d_ocp_qp_dim_memsize.argtypes = ctypes.c_size_t, [i]
        for name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
            getattr(lib, name).restype, getattr(lib, name).argtypes = ctypes.c_size_t, [vp]
        lib.d_ocp_qp_ipm_ws_memsize.restype, lib.d_ocp_qp_ipm_ws_memsize.argtypes = ctypes.c_size_t, [vp, vp]
        lib.d_ocp_qp_dim_create.argtypes = [i, vp, vp]
        lib.d_ocp_qp_dim_set_all.argtypes = [ci, ci, ci, ci, ci, ci, vp]
        for name in ("d_ocp_qp_create", "d_ocp_qp_sol_create", "d_ocp_qp_ipm_arg_create"):
            getattr(lib, name).argtypes = [vp, vp, vp]
        lib.d_ocp_qp_ipm_ws_create.argtypes = [vp, vp, vp, vp]
        lib.d_ocp_qp_ipm_arg_set_default.argtypes = [i, vp]
        lib.d_ocp_qp_ipm_arg_set.argtypes = [ctypes.c_char_p, vp, vp]
        lib.d_ocp_qp_set_all.argtypes = [vp] * 27
        lib.d_ocp_qp_sol_get_all.argtypes = [vp] * 12
        for name in ("d_ocp_qp_set_lbu_mask", "d_ocp_qp_set_ubu_mask", "d_ocp_qp_set_lbx_mask",
                     "d_ocp_qp_set_ubx_mask", "d_ocp_qp_set_lg_mask", "d_ocp_qp_set_ug_mask"):
            getattr(lib, name).argtypes = [i, vp, vp]
        lib.d_ocp_qp_ipm_solve.argtypes = [vp, vp, vp, vp]
        lib.d_ocp_qp_ipm_get_status.argtypes = [vp, ci]
        lib.d_ocp_qp_ipm_get_iter.argtypes = [vp, ci]
        for name in ("stat", "eq", "ineq", "comp"):
            getattr(lib, f"d_ocp_qp_ipm_get_max_res_{name}").argtypes = [vp, ctypes.POINTER(ctypes.c_double)]
        _LIB = lib
    return _LIB


def available() -> bool:
    """HPIPM can be loaded from the CasADi installation."""
    try:
        library()
    except (ImportError, OSError):
        return False
    return True


@dataclass(frozen=True, eq=False)
class OcpDims:
    """Stage dimensions of an OCP QP (k = 0..N): states ``nx[k]``, inputs ``nu[k]`` (``nu[N]`` is
    usually 0), the bounded entries ``idxbx[k]``, ``idxbu[k]`` of x_k and u_k, and ``ng[k]``
    general constraint rows."""

    nx: tuple
    nu: tuple
    idxbx: tuple
    idxbu: tuple
    ng: tuple

    @property
    def N(self) -> int:
        return len(self.nx) - 1

    def stage(self, k: int) -> tuple:
        """(nx, nu, nbx, nbu, ng, nx of stage k+1 (0 for the last stage)) of stage k."""
        nx1 = self.nx[k + 1] if k < self.N else 0
        return self.nx[k], self.nu[k], len(self.idxbx[k]), len(self.idxbu[k]), self.ng[k], nx1


def _buffer(nbytes: int):
    return ctypes.create_string_buffer(max(int(nbytes), 1))


class OcpQP:
    """One OCP QP (:class:`OcpDims`) and HPIPM's IPM solver for it, created once (module doc).

    ``data[field]`` (fields of :data:`QP_FIELDS`) are the QP's arrays; :meth:`bind` makes HPIPM
    read a field from another array (e.g. the output buffer of a CasADi function, so that nothing
    is copied).  ``masks`` maps ``lbu``, ``ubu``, ``lbx``, ``ubx``, ``lg``, ``ug`` to per-stage 0/1
    arrays (0: that side of the bound or row is absent; its value in ``data`` must still be
    finite).  The solution is read in place: :attr:`flat` is a view of the solution's memory and
    :meth:`index` gives the positions of one of its fields, every stage's block in order."""

    def __init__(self, dims: OcpDims, mode: str = "robust", options: dict | None = None,
                 masks: dict | None = None):
        if mode not in IPM_MODES:
            raise ValueError(f"HPIPM mode {mode!r} is not one of {tuple(IPM_MODES)}")
        lib = library()
        self.dims, self.lib, self.mode = dims, lib, mode
        N = dims.N
        self._keep = []                                  # everything HPIPM holds a pointer to
        ints = self._int_array
        self.nbx = [len(i) for i in dims.idxbx]
        self.nbu = [len(i) for i in dims.idxbu]
        self.dim = _buffer(lib.d_ocp_qp_dim_strsize())
        self._dim_mem = _buffer(lib.d_ocp_qp_dim_memsize(N))
        lib.d_ocp_qp_dim_create(N, self.dim, self._dim_mem)
        lib.d_ocp_qp_dim_set_all(ints(dims.nx), ints(dims.nu), ints(self.nbx), ints(self.nbu), ints(dims.ng),
                                 ints([0] * (N + 1)), self.dim)
        self.qp = _buffer(lib.d_ocp_qp_strsize())
        self._qp_mem = _buffer(lib.d_ocp_qp_memsize(self.dim))
        lib.d_ocp_qp_create(self.dim, self.qp, self._qp_mem)
        self.qp_sol = _buffer(lib.d_ocp_qp_sol_strsize())
        self._sol_mem = _buffer(lib.d_ocp_qp_sol_memsize(self.dim))
        lib.d_ocp_qp_sol_create(self.dim, self.qp_sol, self._sol_mem)
        self.arg = _buffer(lib.d_ocp_qp_ipm_arg_strsize())
        self._arg_mem = _buffer(lib.d_ocp_qp_ipm_arg_memsize(self.dim))
        lib.d_ocp_qp_ipm_arg_create(self.dim, self.arg, self._arg_mem)
        lib.d_ocp_qp_ipm_arg_set_default(IPM_MODES[mode], self.arg)
        self.options = {}
        for key, value in (options or {}).items():
            self.set_option(key, value)
        self.ws = _buffer(lib.d_ocp_qp_ipm_ws_strsize())
        self._ws_mem = _buffer(lib.d_ocp_qp_ipm_ws_memsize(self.dim, self.arg))
        lib.d_ocp_qp_ipm_ws_create(self.dim, self.arg, self.ws, self._ws_mem)
        # the QP's arrays and the pointer tables of d_ocp_qp_set_all
        self.sizes = {f: [size(*dims.stage(k)) for k in range(N + 1)] for f, size in QP_FIELDS.items()}
        self.data, self._tables = {}, {}
        for f in QP_FIELDS:
            self.bind(f, np.zeros(sum(self.sizes[f])))
        idx_x = self._int_tables(dims.idxbx)
        idx_u = self._int_tables(dims.idxbu)
        self._nulls = nulls = (ctypes.c_void_p * (N + 1))()        # the soft-constraint fields (none)
        idxs_rev = self._int_tables([[-1] * (self.nbx[k] + self.nbu[k] + dims.ng[k]) for k in range(N + 1)])
        t = self._tables
        self._set_all_args = [t["A"], t["B"], t["b"], t["Q"], t["S"], t["R"], t["q"], t["r"], idx_x, t["lbx"],
                              t["ubx"], idx_u, t["lbu"], t["ubu"], t["C"], t["D"], t["lg"], t["ug"], nulls, nulls,
                              nulls, nulls, nulls, idxs_rev, nulls, nulls, self.qp]
        self._keep += [nulls, idxs_rev, idx_x, idx_u]
        for f, values in (masks or {}).items():       # set once: d_ocp_qp_set_all leaves them alone
            setter = getattr(lib, f"d_ocp_qp_set_{f}_mask")
            for k, m in enumerate(values):
                m = np.ascontiguousarray(m, float)
                if m.size:
                    setter(k, m.ctypes.data, self.qp)
        self._status, self._iter = ctypes.c_int(0), ctypes.c_int(0)
        self._res = ctypes.c_double(0.0)
        self._solution_view()
        self._warm = None

    # ------------------------------------------------------------------ set-up helpers
    def _int_array(self, values):
        arr = (ctypes.c_int * max(len(values), 1))(*[int(v) for v in values])
        self._keep.append(arr)
        return arr

    def _int_tables(self, rows):
        table = (ctypes.c_void_p * len(rows))()
        for k, row in enumerate(rows):
            table[k] = ctypes.cast(self._int_array(row), ctypes.c_void_p)
        return table

    @staticmethod
    def _pointer_table(array: np.ndarray, sizes) -> ctypes.Array:
        table = (ctypes.c_void_p * len(sizes))()
        base, off = array.ctypes.data, 0
        for k, n in enumerate(sizes):
            table[k] = base + 8 * min(off, max(array.size - 1, 0))
            off += n
        return table

    def _solution_view(self) -> None:
        """:attr:`flat` and the stage offsets of ux, π, λ and t in it, from HPIPM's solution
        structure; the vector sizes it holds are checked against the dimensions."""
        dims, N = self.dims, self.dims.N
        head = _Sol.from_address(ctypes.addressof(self.qp_sol))
        base, nbytes = ctypes.addressof(self._sol_mem), ctypes.sizeof(self._sol_mem)
        self.flat = np.frombuffer(self._sol_mem, dtype=np.float64, count=nbytes // 8)
        nb = [self.nbx[k] + self.nbu[k] for k in range(N + 1)]
        want = {"ux": [dims.nu[k] + dims.nx[k] for k in range(N + 1)],
                "pi": [dims.nx[k + 1] for k in range(N)],
                "lam": [2 * nb[k] + 2 * dims.ng[k] for k in range(N + 1)]}
        want["t"] = want["lam"]
        self._offsets = {}
        for f, sizes in want.items():
            vec, offs = getattr(head, f), []
            for k, n in enumerate(sizes):
                pa = vec[k].pa or 0
                if vec[k].m != n or (n and (not base <= pa < base + nbytes or (pa - base) % 8)):
                    raise RuntimeError(f"HPIPM's solution layout is not the one this binding expects ({f}[{k}])")
                offs.append((pa - base) // 8 if n else 0)
            self._offsets[f] = offs

    def index(self, field: str) -> np.ndarray:
        """Positions in :attr:`flat` of a solution field over all stages: ``u``, ``x``, ``ux`` (HPIPM's
        [u_k; x_k]), ``pi``, ``lam`` / ``t`` (stage k's block [lb | lg | ub | ug], lb and ub over the
        bounded u then x entries), or one part of them: ``lam_lb``, ``lam_lg``, ``lam_ub``,
        ``lam_ug``."""
        d, N = self.dims, self.dims.N
        nb = [self.nbx[k] + self.nbu[k] for k in range(N + 1)]
        parts = []
        for k in range(N + 1 if field != "pi" else N):
            if field in ("u", "x", "ux"):
                o = self._offsets["ux"][k]
                lo, n = {"u": (0, d.nu[k]), "x": (d.nu[k], d.nx[k]), "ux": (0, d.nu[k] + d.nx[k])}[field]
            elif field == "pi":
                o, lo, n = self._offsets["pi"][k], 0, d.nx[k + 1]
            else:
                kind, _, side = field.partition("_")
                o = self._offsets[kind][k]
                lo, n = {"": (0, 2 * nb[k] + 2 * d.ng[k]), "lb": (0, nb[k]), "lg": (nb[k], d.ng[k]),
                         "ub": (nb[k] + d.ng[k], nb[k]), "ug": (2 * nb[k] + d.ng[k], d.ng[k])}[side]
            parts.append(o + lo + np.arange(n))
        return np.concatenate(parts).astype(np.intp) if parts else np.zeros(0, np.intp)

    def set_option(self, key: str, value) -> None:
        """One IPM option of HPIPM (``d_ocp_qp_ipm_arg_set``; CasADi's names ``res_g_max``, ... are
        accepted), set before the workspace is created (the constructor's ``options``) or between
        solves."""
        name = CASADI_NAMES.get(key, key)
        if name in INT_OPTIONS:
            v = ctypes.c_int(int(value))
        elif name in DOUBLE_OPTIONS:
            v = ctypes.c_double(float(value))
        else:
            raise KeyError(f"{key!r} is not an HPIPM IPM option ({sorted(INT_OPTIONS | DOUBLE_OPTIONS)})")
        self.lib.d_ocp_qp_ipm_arg_set(name.encode(), ctypes.byref(v), self.arg)
        self.options[name] = value

    def bind(self, field: str, array: np.ndarray) -> None:
        """HPIPM reads ``field`` from ``array`` (float64, contiguous, the stages' blocks concatenated)."""
        n = sum(self.sizes[field])
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != n:
            raise ValueError(f"QP field {field} needs {n} contiguous float64 values")
        self.data[field] = array
        self._tables[field] = table = self._pointer_table(array, self.sizes[field])
        if hasattr(self, "_set_all_args"):
            pos = {"A": 0, "B": 1, "b": 2, "Q": 3, "S": 4, "R": 5, "q": 6, "r": 7, "lbx": 9, "ubx": 10, "lbu": 12,
                   "ubu": 13, "C": 14, "D": 15, "lg": 16, "ug": 17}[field]
            self._set_all_args[pos] = table

    # ------------------------------------------------------------------ solve
    def solve(self, warm_start: int = 0, iter_max: int | None = None) -> tuple[int, int]:
        """Solve the QP in ``data``; the solution is in :attr:`flat`.  ``warm_start``: HPIPM's
        (0: its own initial point; 3: hot start from the point in :attr:`flat`, which the caller
        wrote); ``iter_max``: HPIPM's iteration limit for this solve (default: the current one).
        Returns (HPIPM's status, its iterations); status 0: solved to the tolerances."""
        lib = self.lib
        if warm_start != self._warm:
            self.set_option("warm_start", warm_start)
            self._warm = warm_start
        if iter_max is not None and iter_max != self.options.get("iter_max"):
            self.set_option("iter_max", iter_max)
        lib.d_ocp_qp_set_all(*self._set_all_args)
        lib.d_ocp_qp_ipm_solve(self.qp, self.qp_sol, self.arg, self.ws)
        lib.d_ocp_qp_ipm_get_status(self.ws, ctypes.byref(self._status))
        lib.d_ocp_qp_ipm_get_iter(self.ws, ctypes.byref(self._iter))
        return self._status.value, self._iter.value

    def solution(self) -> dict:
        """The solution through HPIPM's own accessor (``d_ocp_qp_sol_get_all``): fields of
        :data:`SOL_FIELDS`, every stage's block concatenated (a copy; :attr:`flat` is the view)."""
        d, N = self.dims, self.dims.N
        nb = [self.nbx[k] + self.nbu[k] for k in range(N + 1)]
        out, tables = {}, {}
        for f, size in SOL_FIELDS.items():
            sizes = [size(d.nx[k], d.nu[k], nb[k], d.ng[k], d.nx[k + 1] if k < N else 0) for k in range(N + 1)]
            out[f] = np.zeros(sum(sizes))
            tables[f] = self._pointer_table(out[f], sizes)
        t = tables
        self.lib.d_ocp_qp_sol_get_all(self.qp_sol, t["u"], t["x"], self._nulls, self._nulls, t["pi"], t["lam_lb"],
                                      t["lam_ub"], t["lam_lg"], t["lam_ug"], self._nulls, self._nulls)
        return out

    def residuals(self) -> dict:
        """HPIPM's max residuals of the last solve (stationarity, equalities, inequalities,
        complementarity)."""
        out = {}
        for name in ("stat", "eq", "ineq", "comp"):
            getattr(self.lib, f"d_ocp_qp_ipm_get_max_res_{name}")(self.ws, ctypes.byref(self._res))
            out[name] = self._res.value
        return out

"""A converted NLP (:class:`~.casadi_nlp.CasadiNLP`) and the CasADi solver of one plugin on it:
:class:`CompiledNLP` (IPOPT bundled with CasADi, fatrop; the SQP subclass in :mod:`.casadi_sqp`),
called through a :class:`~.fastcall.FastCall`, and :class:`NLPSolution`, the outcome of one solve
under the success rule of :mod:`..result`."""

from __future__ import annotations

import time
from collections import namedtuple

import numpy as np

from ..defaults import FATROP, ipopt_options
from ..result import SUCCESS
from .casadi_nlp import CasadiNLP, casadi_module
from .fastcall import FastCall
from .fatrop import fatrop_status
from .ipopt import status_from_name
from .options import FATROP_PREFIX

__all__ = ["CompiledNLP", "NLPSolution", "nlpsol_options"]


def nlpsol_options(plugin: str, options: dict, warm: bool) -> dict:
    """nlpsol options: IPOPT's (:mod:`..defaults`) or fatrop's (user options named ``fatrop.NAME``)."""
    opts = {"print_time": False}
    n = len(FATROP_PREFIX)
    if plugin == "ipopt":
        opts["ipopt"] = ipopt_options(warm, {k: v for k, v in options.items() if not k.startswith(FATROP_PREFIX)})
    else:
        opts["fatrop"] = {**FATROP, **{k[n:]: v for k, v in options.items() if k.startswith(FATROP_PREFIX)}}
    return opts


#: one solve of a compiled NLP: success (the rule of :mod:`..result`), normalised status, the
#: primal-dual solution, the objective, the iterations and the solver's words
NLPSolution = namedtuple("NLPSolution", "ok status w lam_g lam_x f iterations message stats")



class CompiledNLP:
    """A :class:`CasadiNLP` and the CasADi solver of one plugin (``ipopt``, ``fatrop``), called
    through a :class:`FastCall`; subclasses (:mod:`.casadi_sqp`) change ``layout`` and
    :meth:`make_solver`."""

    layout = "fatrop"

    def __init__(self, pyomo_model, plugin: str, options: dict, warm: bool = False):
        t0 = time.perf_counter()
        self.nlp = nlp = CasadiNLP(pyomo_model, self.layout)
        if plugin == "fatrop" and not nlp.staged:
            raise ValueError("casadi_fatrop needs a thrust_nmpc NMPC model (stage-wise x, u)")
        self.pyomo_model, self.plugin = pyomo_model, plugin
        #: the CasADi nlpsol Function
        self.nlpsol = self.make_solver(plugin, dict(options), warm)
        self._checks = None
        self.call = FastCall(self.nlpsol)
        a = self.call.arg                 # nlpsol inputs: x0 p lbx ubx lbg ubg lam_x0 lam_g0
        a[2][:], a[3][:], a[4][:], a[5][:] = nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg
        self.ready()
        self.compile_s = time.perf_counter() - t0

    def _finite_at(self, w, pval) -> bool:
        """The objective is finite at (w, p) (CasADi's own evaluation of the NLP's f: a NaN or inf in
        w reaches it, as it sums squares of every state and input; one call, a few % of a solve)."""
        if self._checks is None:
            self._checks = self.nlpsol.get_function("nlp_f")
        return bool(np.isfinite(float(self._checks(w, pval))))

    def ready(self) -> None:
        """Hook after the solver's FastCall exists (subclasses bind checks to its outputs)."""

    def make_solver(self, plugin: str, options: dict, warm: bool):
        nlp = self.nlp
        opts = nlpsol_options(plugin, options, warm)
        if plugin == "fatrop":
            opts.update({"structure_detection": "auto", "equality": nlp.eq, "debug": False})
        return casadi_module().nlpsol("S", plugin, nlp.nlp_dict(), opts)

    def run(self, call: FastCall, w0, pval, lam_g0=None, lam_x0=None):
        """Evaluate an nlpsol's FastCall from (w0, pval, multipliers); returns (stats, w, f, g,
        lam_x, lam_g), the arrays copied out of the buffers."""
        a = call.arg
        a[0][:], a[1][:] = w0, pval
        if lam_g0 is None:
            a[6].fill(0.0)
            a[7].fill(0.0)
        else:
            a[6][:], a[7][:] = lam_x0, lam_g0
        call()
        r = call.res                       # nlpsol outputs: x f g lam_x lam_g lam_p
        return call.stats(), r[0].copy(), float(r[1][0]), r[2].copy(), r[3].copy(), r[4].copy()

    def solve(self, w0, pval, lam_g0=None, lam_x0=None) -> NLPSolution:
        """One solve from the start ``w0`` (and multipliers) with parameters ``pval`` (ordered as
        ``nlp.param_objs``)."""
        if self.plugin == "fatrop" and not self._finite_at(w0, pval):
            # fatrop does not stop on a NaN or inf at its start (it loops in its first iteration): not called
            return NLPSolution(False, "numerical_error", np.asarray(w0, float), np.zeros(len(self.nlp.lbg)),
                               np.zeros(len(w0)), float("nan"), 0,
                               "the NLP functions are not finite at the start point (fatrop not called)", {})
        st, w, f, _, lam_x, lam_g = self.run(self.call, w0, pval, lam_g0, lam_x0)
        name = str(st.get("return_status", ""))
        if self.plugin == "fatrop" and name.lstrip("-").isdigit():      # fatrop reports its flag as a number
            word, status = fatrop_status(name)
            name = f"fatrop: {word} ({name})"
        else:
            status = status_from_name(name, bool(st.get("success", False)))
        return NLPSolution(status in SUCCESS, status, w, lam_g, lam_x, f, int(st.get("iter_count", -1)), name, st)



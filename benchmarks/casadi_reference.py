"""Plain CasADi reference of the u-NMPC / NMPC-t problems, written directly in CasADi (not
through thrust_nmpc's formulations): the yardstick of ``bench_solvers.py``.

IPOPT and fatrop: decision vector stage-wise [x_0, u_0, x_1, u_1, ..., x_N] (required by fatrop's
structure detection), x_0 tied to the parameter p = (x_k, ψ) by an equality constraint.
``solver="sqp"``: CasADi's sqpmethod with HPIPM on the OCP structure, x_0 = p substituted (decision
vector [u_0, x_1, u_1, ..., x_N], HPIPM's nx = [0, 6, ..., 6]), exact Hessian, tolerances 1e-8,
HPIPM robust with residuals 1e-10 and infinite bounds at 1e4 (thrust_nmpc's defaults), warm start by
the previous solution and multipliers shifted one stage, the last repeated.
"""

import time

import casadi as ca
import numpy as np


class CasadiReference:
    def __init__(self, N, Q, R, P=None, delta=None, g=9.81, dt=0.1, T_limit=19.62, eps=np.radians(10.0),
                 solver="ipopt", tol=1e-9):
        nx, nu = 6, 3
        sqp = solver == "sqp"
        p = ca.SX.sym("p", nx + 1)
        psi = p[nx]
        w, lbw, ubw, gs, lbg, ubg, eq = [], [], [], [], [], [], []
        J = 0
        if sqp:
            Xk = p[:nx]
        else:
            Xk = ca.SX.sym("x0", nx)
            w.append(Xk); lbw += [-ca.inf] * nx; ubw += [ca.inf] * nx
            gs.append(Xk - p[:nx]); lbg += [0] * nx; ubg += [0] * nx; eq += [True] * nx
        ue = np.array([g, 0, 0])
        for k in range(N):
            Uk = ca.SX.sym(f"u{k}", nu)
            w.append(Uk); lbw += [0, -eps, -eps]; ubw += [T_limit, eps, eps]
            J += ca.mtimes([Xk.T, Q, Xk]) + ca.mtimes([(Uk - ue).T, R, (Uk - ue)])
            T, ph, th = Uk[0], Uk[1], Uk[2]
            a = ca.vertcat(T * (ca.cos(ph) * ca.sin(th) * ca.cos(psi) + ca.sin(ph) * ca.sin(psi)),
                           T * (ca.cos(ph) * ca.sin(th) * ca.sin(psi) - ca.sin(ph) * ca.cos(psi)),
                           -g + T * ca.cos(ph) * ca.cos(th))
            Xn = ca.vertcat(Xk[:3] + dt * Xk[3:] + dt**2 / 2 * a, Xk[3:] + dt * a)
            Xk1 = ca.SX.sym(f"x{k + 1}", nx)
            w.append(Xk1); lbw += [-ca.inf] * nx; ubw += [ca.inf] * nx
            gs.append(Xk1 - Xn); lbg += [0] * nx; ubg += [0] * nx; eq += [True] * nx
            Xk = Xk1
        if P is not None:
            J += ca.mtimes([Xk.T, P, Xk])
            gs.append(ca.mtimes([Xk.T, P, Xk]) - delta); lbg += [-ca.inf]; ubg += [0]; eq += [False]
        nlp = {"x": ca.vertcat(*w), "p": p, "f": J, "g": ca.vertcat(*gs)}
        if sqp:
            ng = [0] * N + [1 if P is not None else 0]
            opts = {"qpsol": "hpipm", "print_time": False, "print_header": False, "print_iteration": False,
                    "print_status": False, "tol_pr": 1e-8, "tol_du": 1e-8, "min_step_size": 1e-16, "max_iter": 50,
                    "error_on_fail": False,
                    "qpsol_options": {"N": N, "nx": [0] + [nx] * N, "nu": [nu] * N + [0], "ng": ng, "inf": 1e4,
                                      "print_problem": False, "print_time": False, "error_on_fail": False,
                                      "hpipm": {"mode": "robust", "iter_max": 50, "res_g_max": 1e-10,
                                                "res_b_max": 1e-10, "res_d_max": 1e-10, "res_m_max": 1e-10}}}
            solver = "sqpmethod"
        elif solver == "ipopt":
            opts = {"ipopt": {"tol": tol, "print_level": 0, "sb": "yes", "bound_relax_factor": 0.0,
                              "warm_start_init_point": "yes", "mu_init": 1e-5, "mu_strategy": "adaptive",
                              "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9,
                              "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                              "warm_start_slack_bound_frac": 1e-9},
                    "print_time": False}
        else:
            opts = {"structure_detection": "auto", "equality": eq, "print_time": False, "debug": False,
                    "fatrop": {"print_level": 0, "tol": tol, "mu_init": 1e-1}}
        self.nlp = nlp
        self.S = ca.nlpsol("S", solver, nlp, opts)
        self.lbw, self.ubw, self.lbg, self.ubg = map(np.array, (lbw, ubw, lbg, ubg))
        self.N, self.nx, self.nu, self.solver, self.sqp = N, nx, nu, solver, sqp
        self.w0, self.lam_g, self.lam_x = None, None, None
        stage = nx + nu
        if sqp:
            self.ix = np.array([[(k - 1) * stage + nu + j for j in range(nx)] for k in range(1, N + 1)])
            self.iu = np.array([[k * stage + j for j in range(nu)] for k in range(N)])
        else:
            self.ix = np.array([[k * stage + j for j in range(nx)] for k in range(N + 1)])
            self.iu = np.array([[k * stage + nx + j for j in range(nu)] for k in range(N)])

    def solve(self, x, psi=0.0):
        pval = np.r_[x, psi]
        args = dict(p=pval, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        if self.w0 is None:
            w0 = np.zeros(len(self.lbw))
            w0[self.iu[:, 0]] = 9.81
            if not self.sqp:
                w0[self.ix[0]] = x
            args["x0"] = w0
        elif self.sqp:                           # shifted primal and dual, the last stage repeated
            stage, nd = self.nx + self.nu, self.nx
            w, lg, lx = self.w0.copy(), self.lam_g.copy(), self.lam_x.copy()
            w[:-stage] = self.w0[stage:]
            lx[:-stage] = self.lam_x[stage:]
            lg[:(self.N - 1) * nd] = self.lam_g[nd:self.N * nd]
            args.update(x0=w, lam_g0=lg, lam_x0=lx)
        else:
            w = self.w0.copy()
            stage = self.nx + self.nu
            w[:-stage] = self.w0[stage:]
            w[self.ix[0]] = x
            args["x0"] = w
            args["lam_g0"] = self.lam_g          # previous multipliers, unshifted
            args["lam_x0"] = self.lam_x
        t0 = time.perf_counter()
        r = self.S(**args)
        dt = time.perf_counter() - t0
        st = self.S.stats()
        w = np.array(r["x"]).ravel()
        self.w0, self.lam_g, self.lam_x = w, np.array(r["lam_g"]).ravel(), np.array(r["lam_x"]).ravel()
        return w[self.iu[0]], dt, st.get("iter_count", -1), bool(st.get("success", False)), w

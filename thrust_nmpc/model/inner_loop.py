"""The vehicle's inner loop as first-order lags, and the translational dynamics it drives: the
equations of the inner-loop-aware prediction model (issue 10).  numpy only; the step is written
once against ``sin``/``cos`` (numpy's or Pyomo's), like :func:`.dynamics.acceleration`.

The paper's model (1) assumes that roll, pitch and thrust follow their set-points instantly.  On
the Crazyflie the onboard loop (500 Hz) tracks the set-points s = (T_c, φ_c, θ_c) sent at 10 Hz
with a lag (Section VII).  Continuous model, with ψ held over the sample (Section II-A):

    τ_φ φ̇ = k_φ φ_c − φ,    τ_θ θ̇ = k_θ θ_c − θ,    τ_T Ṫ = k_T T_c − T   (τ_T = 0: T = k_T T_c)
    ṗ = v,    v̇ = a_ψ(T, φ, θ) + d                   (a_ψ of (3), :func:`.dynamics.acceleration`)
    ḋ = 0                                            (offset-free: a constant acceleration bias)

**Discretisation over one sample** Δt, the set-points held constant:

* the lags exactly: y(t) = λ(t) y(0) + (1 − λ(t)) k s with λ(t) = e^{−t/τ}; τ = 0 is the
  instantaneous loop, λ(t) = 0 for t > 0 (the right limit is used at t = 0 as well);
* (p, v) by the classical RK4 with ``substeps`` substeps h = Δt/n, the lag outputs taken from
  their exact solution at the RK4 stage times.  As v̇ does not depend on (p, v), RK4 is then a
  quadrature: per substep v += h/6 (a(t) + 4 a(t+h/2) + a(t+h)) (Simpson's rule) and
  p += h v + h²/6 (a(t) + 2 a(t+h/2)).  Unrolled over the substeps (:class:`Discretisation`):

      p⁺ = p + Δt v + Σ_n c_n (a_n + d),    v⁺ = v + Σ_n b_n (a_n + d),

  a_n = a_ψ(y(t_n)) at the 2n + 1 nodes t_n = 0, h/2, h, …, Δt; Σ b_n = Δt and Σ c_n = Δt²/2,
  exact when a(t) is a polynomial of degree ≤ 2 in t (≤ 3 for v).  With every τ = 0 and every
  gain 1 the step is (1) exactly (tested).

**State layout** (:class:`Layout`): x = [x, y, z, vx, vy, vz, φ, θ, (T), (d_x, d_y, d_z)]; the
inputs are the set-points u = [T_c, φ_c, θ_c] (bounded by U (4)).

**Steady state** (the offset-free target): the set-point s_s that holds the vehicle still against a
bias d gives a_ψ(y_s) + d = 0, i.e. y_s is the feedback-linearisation map (22) at the virtual
acceleration −d (:func:`steady_state_terms`), and s_s = y_s / k.

Parameter table (vehicle file ``[inner_loop]``, or a flight design's ``[inner_loop]`` over it):

=============  =======  ========================================================================
key            default  meaning
=============  =======  ========================================================================
tau_roll       0.13     roll time constant τ_φ [s] (Crazyflie 2.x: 63 % of a step in 0.12-0.15 s)
tau_pitch      0.13     pitch time constant τ_θ [s]
gain_roll      1.0      steady-state gain k_φ of roll / roll set-point (one identified model: 0.92)
gain_pitch     1.0      k_θ
tau_thrust     0.1      motor (thrust) time constant τ_T [s] (0.07-0.14 s); 0 = no thrust state
gain_thrust    1.0      k_T = thrust produced / thrust commanded (a thrust-coefficient error)
substeps       2        RK4 substeps per sample (>= 1)
=============  =======  ========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np

from ..errors import ParameterError
from .dynamics import acceleration
from .local_controller import feedback_law_terms

def hover_jacobian(g: float) -> np.ndarray:
    """∂a_0/∂(T, φ, θ) of (3) at hover (g, 0, 0), yaw ψ = 0 (rows a_x, a_y, a_z): a ≈ (g θ, −g φ, ΔT)."""
    return np.array([[0.0, 0.0, g], [0.0, -g, 0.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class InnerLoop:
    """The inner loop's first-order lags (module doc for the parameter table)."""

    tau_roll: float = 0.13
    tau_pitch: float = 0.13
    gain_roll: float = 1.0
    gain_pitch: float = 1.0
    tau_thrust: float = 0.1
    gain_thrust: float = 1.0
    substeps: int = 2

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "substeps":
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                    raise ParameterError(f"inner_loop.substeps={v!r} must be an integer >= 1")
                object.__setattr__(self, "substeps", int(v))
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"inner_loop.{f.name}={v!r} must be a finite number")
            if f.name.startswith("tau") and v < 0:
                raise ParameterError(f"inner_loop.{f.name}={v!r} must be >= 0 (0: no lag)")
            if f.name.startswith("gain") and v <= 0:
                raise ParameterError(f"inner_loop.{f.name}={v!r} must be > 0")
            object.__setattr__(self, f.name, float(v))

    @classmethod
    def from_dict(cls, data, source: str = "inner_loop", base: "InnerLoop | None" = None) -> "InnerLoop":
        """An :class:`InnerLoop` from a table (over ``base``); an unknown key is an error naming it."""
        if not isinstance(data, dict):
            raise ParameterError(f"{source}: [inner_loop] must be a table, got {type(data).__name__}")
        allowed = {f.name for f in fields(cls)}
        unknown = set(data) - allowed
        if unknown:
            raise ParameterError(f"{source}: unknown [inner_loop] keys {sorted(unknown)}; allowed: {sorted(allowed)}")
        values = {f.name: getattr(base or cls(), f.name) for f in fields(cls)}
        values.update(data)
        try:
            return cls(**values)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    @property
    def thrust_state(self) -> bool:
        """The thrust is a state (τ_T > 0)."""
        return self.tau_thrust > 0

    @property
    def gains(self) -> np.ndarray:
        """(k_T, k_φ, k_θ): steady-state output / set-point of the three channels."""
        return np.array([self.gain_thrust, self.gain_roll, self.gain_pitch])

    @property
    def taus(self) -> np.ndarray:
        """(τ_T, τ_φ, τ_θ)."""
        return np.array([self.tau_thrust, self.tau_roll, self.tau_pitch])

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def lag_factor(tau: float, t) -> np.ndarray:
    """λ(t) = e^{−t/τ} of a first-order lag; τ = 0: 0 (the right limit, also at t = 0)."""
    t = np.asarray(t, float)
    return np.exp(-t / tau) if tau > 0 else np.zeros_like(t)


@dataclass(frozen=True)
class Layout:
    """Which states the model carries: the thrust lag (``thrust``) and the bias d (``disturbance``)."""

    thrust: bool = True
    disturbance: bool = False

    @property
    def nz(self) -> int:
        """States that the controller steers: p, v, φ, θ (and T)."""
        return 8 + int(self.thrust)

    @property
    def nx(self) -> int:
        return self.nz + 3 * int(self.disturbance)

    @property
    def i_thrust(self) -> int | None:
        return 8 if self.thrust else None

    @property
    def i_disturbance(self) -> slice | None:
        return slice(self.nz, self.nz + 3) if self.disturbance else None

    @property
    def lag_indices(self) -> tuple[int, ...]:
        """Indices of the lag states (φ, θ, [T])."""
        return (6, 7, 8) if self.thrust else (6, 7)

    @property
    def state_names(self) -> tuple[str, ...]:
        return (("x", "y", "z", "vx", "vy", "vz", "phi", "theta") + (("T",) if self.thrust else ())
                + (("d_x", "d_y", "d_z") if self.disturbance else ()))


@dataclass(frozen=True, eq=False)
class Discretisation:
    """The coefficients of one sample of the model (module doc): node times ``t`` (M,), quadrature
    weights ``c`` (position) and ``b`` (velocity) (M,), the lag factors λ(t_n) of (T, φ, θ) at the
    nodes ``lam_nodes`` (M, 3) and over the whole sample ``lam_step`` (3,)."""

    t: np.ndarray
    c: np.ndarray
    b: np.ndarray
    lam_nodes: np.ndarray
    lam_step: np.ndarray

    @classmethod
    def of(cls, loop: InnerLoop, dt: float, layout: Layout) -> "Discretisation":
        n = loop.substeps
        h = dt / n
        M = 2 * n + 1
        t = np.arange(M) * h / 2
        c, b = np.zeros(M), np.zeros(M)
        for i in range(n):                              # substep i: nodes 2i, 2i+1, 2i+2
            later = n - 1 - i                           # substeps after i, whose p integrates v_i's increment
            for node, wv, wp in ((2 * i, 1 / 6, 1 / 6), (2 * i + 1, 4 / 6, 2 / 6), (2 * i + 2, 1 / 6, 0.0)):
                b[node] += h * wv
                c[node] += h * h * wp + h * later * h * wv
        taus = loop.taus.copy()
        if not layout.thrust:
            taus[0] = 0.0                              # the thrust follows k_T T_c at once
        lam_nodes = np.stack([lag_factor(tau, t) for tau in taus], axis=1)
        lam_step = np.array([float(lag_factor(tau, dt)) for tau in taus])
        return cls(t, c, b, lam_nodes, lam_step)


def _lin(*pairs):
    """Σ a_i x_i over the pairs (a_i, x_i) with a_i != 0 (numpy arrays or Pyomo terms)."""
    terms = [a * x if a != 1.0 else x for a, x in pairs if a != 0.0]
    if not terms:
        return 0.0
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def node_outputs(x, s, loop: InnerLoop, layout: Layout, disc: Discretisation) -> list[tuple]:
    """(T, φ, θ) of the inner loop at each node t_n, from the state x (a sequence of nx terms) and
    the set-points s = (T_c, φ_c, θ_c): y(t_n) = λ(t_n) y(0) + (1 − λ(t_n)) k s."""
    k = loop.gains
    y0 = (x[8] if layout.thrust else None, x[6], x[7])
    out = []
    for lam in disc.lam_nodes:
        y = []
        for ch in range(3):
            if ch == 0 and not layout.thrust:
                y.append(_lin((k[0], s[0])))
            else:
                y.append(_lin((float(lam[ch]), y0[ch]), ((1 - float(lam[ch])) * k[ch], s[ch])))
        out.append(tuple(y))
    return out


def node_accelerations(x, s, psi, loop: InnerLoop, layout: Layout, disc: Discretisation, g: float,
                       sin: Callable = np.sin, cos: Callable = np.cos) -> list[tuple]:
    """a_ψ(y(t_n)) of (3) at every node (without the bias d): a list of (a_x, a_y, a_z)."""
    return [acceleration(T, phi, th, psi, g, sin=sin, cos=cos) for T, phi, th in node_outputs(x, s, loop, layout, disc)]


def step_from_accelerations(x, s, acc, loop: InnerLoop, layout: Layout, disc: Discretisation) -> list:
    """x⁺ of one sample (module doc) from the node accelerations ``acc`` (:func:`node_accelerations`)."""
    d = [x[layout.nz + q] for q in range(3)] if layout.disturbance else None
    k = loop.gains
    dt = float(disc.t[-1])
    out = []
    for q in range(3):                                 # p⁺ = p + Δt v + Σ c_n (a_n + d)
        out.append(_lin((1.0, x[q]), (dt, x[3 + q]), *[(float(c), a[q]) for c, a in zip(disc.c, acc)],
                        *([(dt * dt / 2, d[q])] if d is not None else [])))
    for q in range(3):                                 # v⁺ = v + Σ b_n (a_n + d)
        out.append(_lin((1.0, x[3 + q]), *[(float(b), a[q]) for b, a in zip(disc.b, acc)],
                        *([(dt, d[q])] if d is not None else [])))
    lam = disc.lam_step
    out.append(_lin((float(lam[1]), x[6]), ((1 - float(lam[1])) * k[1], s[1])))
    out.append(_lin((float(lam[2]), x[7]), ((1 - float(lam[2])) * k[2], s[2])))
    if layout.thrust:
        out.append(_lin((float(lam[0]), x[8]), ((1 - float(lam[0])) * k[0], s[0])))
    if d is not None:
        out.extend(d)
    return out


def step_terms(x, s, psi, loop: InnerLoop, layout: Layout, disc: Discretisation, g: float,
               sin: Callable = np.sin, cos: Callable = np.cos) -> list:
    """x⁺ of one sample (module doc): ``x`` a sequence of nx terms, ``s`` of 3 (numpy arrays, which
    may carry a batch dimension, or Pyomo expressions); returns the nx terms of x⁺."""
    acc = node_accelerations(x, s, psi, loop, layout, disc, g, sin=sin, cos=cos)
    return step_from_accelerations(x, s, acc, loop, layout, disc)


def steady_state_terms(d, psi, g: float, loop: InnerLoop, sqrt: Callable = np.sqrt, asin: Callable = np.arcsin,
                       atan: Callable = np.arctan, sin: Callable = np.sin, cos: Callable = np.cos):
    """The steady state against a constant bias d = (d_x, d_y, d_z): the inner-loop outputs
    y_s = (T_s, φ_s, θ_s) with a_ψ(y_s) + d = 0 — the map (22) at the virtual acceleration −d — and
    the set-points s_s = y_s / k.  Returns (y_s, s_s), two 3-tuples of terms."""
    y = feedback_law_terms(-d[0], -d[1], -d[2], psi, g, sqrt=sqrt, asin=asin, atan=atan, sin=sin, cos=cos)
    k = loop.gains
    return y, tuple(y[i] * (1.0 / k[i]) if k[i] != 1.0 else y[i] for i in range(3))


@dataclass(frozen=True, eq=False)
class LinearStructure:
    """One sample of the steered part z = (p, v, φ, θ, [T]) at yaw ψ = 0 in the affine-plus-
    nonlinear form the certificates use (:mod:`thrust_nmpc.certificates.flight`):

        z⁺ = A0 z + B0 s + Σ_n W_n a_0(y_n) + w0,     y_n = Mz_n z + Ms_n s,

    with a_0 of (3) at ψ = 0 and w0 the gravity term (absorbed here: a_0 includes −g e_z, so
    w0 = 0).  ``A``, ``B`` are the linearisation at hover (z_e, s_e): A = A0 + Σ W_n J Mz_n,
    B = B0 + Σ W_n J Ms_n with J = :func:`hover_jacobian`."""

    A0: np.ndarray
    B0: np.ndarray
    W: np.ndarray        # (M, nz, 3)
    Mz: np.ndarray       # (M, 3, nz)
    Ms: np.ndarray       # (M, 3, 3)
    A: np.ndarray
    B: np.ndarray
    J: np.ndarray


def linear_structure(loop: InnerLoop, layout: Layout, dt: float, g: float) -> LinearStructure:
    """The coefficients of :func:`step_terms` (same :class:`Discretisation`) as matrices, for the
    steered states (the bias d is a parameter here, d = 0), and the linearisation at hover."""
    disc = Discretisation.of(loop, dt, layout)
    nz = layout.nz
    k = loop.gains
    M = len(disc.t)
    A0 = np.eye(nz)
    A0[:3, 3:6] = dt * np.eye(3)
    B0 = np.zeros((nz, 3))
    lam = disc.lam_step
    A0[6, 6], B0[6, 1] = lam[1], (1 - lam[1]) * k[1]
    A0[7, 7], B0[7, 2] = lam[2], (1 - lam[2]) * k[2]
    if layout.thrust:
        A0[8, 8], B0[8, 0] = lam[0], (1 - lam[0]) * k[0]
    W = np.zeros((M, nz, 3))
    Mz = np.zeros((M, 3, nz))
    Ms = np.zeros((M, 3, 3))
    for n in range(M):
        W[n, :3, :] = disc.c[n] * np.eye(3)
        W[n, 3:6, :] = disc.b[n] * np.eye(3)
        ln = disc.lam_nodes[n]
        for ch, idx in ((1, 6), (2, 7)):
            Mz[n, ch, idx] = ln[ch]
            Ms[n, ch, ch] = (1 - ln[ch]) * k[ch]
        if layout.thrust:
            Mz[n, 0, 8] = ln[0]
            Ms[n, 0, 0] = (1 - ln[0]) * k[0]
        else:
            Ms[n, 0, 0] = k[0]
    J = hover_jacobian(g)
    A = A0 + np.einsum("nij,jk,nkl->il", W, J, Mz)
    B = B0 + np.einsum("nij,jk,nkl->il", W, J, Ms)
    return LinearStructure(A0, B0, W, Mz, Ms, A, B, J)


def hover_outputs(g: float) -> tuple[float, float, float]:
    """y_e = (T, φ, θ) at hover without bias: (g, 0, 0)."""
    return (g, 0.0, 0.0)


def deviation_terms(x, psi, loop: InnerLoop, layout: Layout, g: float, sqrt: Callable = np.sqrt,
                    asin: Callable = np.arcsin, atan: Callable = np.arctan, sin: Callable = np.sin,
                    cos: Callable = np.cos) -> tuple[list, tuple]:
    """The deviation e_x of the state from its target, in the yaw frame, and the target set-point
    s_s: returns (e_x as nx terms, s_s as 3 terms).

    The target (x_s, s_s) is the steady state at the origin against the bias d carried by the state
    (none without ``layout.disturbance``): p = 0, v = 0, lag states y_s (:func:`steady_state_terms`).
    Position and velocity deviations are rotated by −ψ (the yaw frame, where the dynamics do not
    depend on ψ: a_ψ = R_z(ψ) a_0); the bias has deviation 0 (its target is itself)."""
    if layout.disturbance:
        d = [x[layout.nz + q] for q in range(3)]
        y_s, s_s = steady_state_terms(d, psi, g, loop, sqrt=sqrt, asin=asin, atan=atan, sin=sin, cos=cos)
    else:
        y_s = hover_outputs(g)
        s_s = tuple(y_s[i] / loop.gains[i] for i in range(3))
    c, s = cos(psi), sin(psi)
    e = [c * x[0] + s * x[1], -s * x[0] + c * x[1], x[2],
         c * x[3] + s * x[4], -s * x[3] + c * x[4], x[5],
         x[6] - y_s[1], x[7] - y_s[2]]
    if layout.thrust:
        e.append(x[8] - y_s[0])
    if layout.disturbance:
        e.extend([0.0, 0.0, 0.0])
    return e, s_s


def from_yaw_frame(e, psi) -> np.ndarray:
    """The inverse rotation of :func:`deviation_terms` for the (p, v) pairs: world-frame vectors
    from yaw-frame ones (numpy, ``e`` (..., n) with n >= 6)."""
    e = np.array(e, float, copy=True)
    c, s = np.cos(psi), np.sin(psi)
    for i in (0, 3):
        a, b = e[..., i].copy(), e[..., i + 1].copy()
        e[..., i], e[..., i + 1] = c * a - s * b, s * a + c * b
    return e


def _columns(a, n):
    a = np.asarray(a, float)
    if a.shape[-1] != n:
        raise ParameterError(f"expected arrays with last dimension {n}, got shape {a.shape}")
    return [a[..., j] for j in range(n)]


def step_array(x, u, psi, loop: InnerLoop, layout: Layout, disc: Discretisation, g: float) -> np.ndarray:
    """:func:`step_terms` vectorised over leading dimensions: x (..., nx), u (..., 3) -> (..., nx)."""
    out = step_terms(_columns(x, layout.nx), _columns(u, 3), np.asarray(psi, float), loop, layout, disc, g)
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def deviation_array(x, psi, loop: InnerLoop, layout: Layout, g: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`deviation_terms` vectorised: (e_x (..., nx), s_s (..., 3))."""
    with np.errstate(invalid="ignore", divide="ignore"):
        e, s_s = deviation_terms(_columns(x, layout.nx), np.asarray(psi, float), loop, layout, g,
                                 asin=lambda z: np.arcsin(np.clip(z, -1.0, 1.0)))
    e = np.stack(np.broadcast_arrays(*e), axis=-1)
    return e, np.stack(np.broadcast_arrays(*s_s), axis=-1) + np.zeros(e.shape[:-1] + (1,))


def target_state(d, psi, loop: InnerLoop, layout: Layout, g: float) -> np.ndarray:
    """x_s (..., nx): the steady state at the origin against the bias ``d`` (..., 3) at the yaw
    ``psi`` (...) (zeros in the bias states without them); vectorised over the leading axes."""
    d, psi = np.asarray(d, float), np.asarray(psi, float)
    x = np.zeros(np.broadcast_shapes(d.shape[:-1], psi.shape) + (layout.nx,))
    if layout.disturbance:
        x[..., layout.i_disturbance] = d
        y_s, _ = steady_state_terms(np.moveaxis(d, -1, 0), psi, g, loop)
    else:
        y_s = hover_outputs(g)
    x[..., 6], x[..., 7] = y_s[1], y_s[2]
    if layout.thrust:
        x[..., 8] = y_s[0]
    return x

"""The vehicle's inner loop — roll and pitch as first- or second-order responses to their
set-points, the thrust as a first-order motor lag, each with an optional dead time — and the
translational dynamics it drives: the equations of the inner-loop-aware prediction model.  numpy
(and scipy's matrix exponential for the coefficients); the step is written once against
``sin``/``cos`` (numpy's or Pyomo's), like :func:`.dynamics.acceleration`.

The paper's model (1) assumes that roll, pitch and thrust follow their set-points instantly.  On
the Crazyflie the onboard loop (500 Hz) tracks the set-points s = (T_c, φ_c, θ_c) sent at 10 Hz
with a lag (Section VII).  Continuous model, with ψ held over the sample (Section II-A), for each
channel c ∈ {T, φ, θ} with input u_c(t) = s_c(t − L_c) (dead time L_c):

* first order (``order = 1`` for roll/pitch; always for the thrust):  τ_c ẏ_c = k_c u_c − y_c
  (τ_c = 0: y_c = k_c u_c, no lag);
* second order (``order = 2``, roll and pitch):  ÿ_c + 2 ζ_c ω_c ẏ_c + ω_c² y_c = ω_c² k_c u_c
  (the rates φ̇, θ̇ are then states);
* ṗ = v,    v̇ = a_ψ(T, φ, θ) + d           (a_ψ of (3), :func:`.dynamics.acceleration`);
* ḋ = 0                                    (offset-free: a constant acceleration bias).

**The previous set-point as a state.**  With a dead time 0 < L_c < Δt the set-point sent at t_k
acts from t_k + L_c, and over [t_k, t_k + L_c) the inner loop is still driven by the one sent
before, s_{k−1}.  The model then carries s_prev = s_{k−1} as three states (s_prev⁺ = s), so that
the dead time is modelled **exactly** and each sample still couples only (x(i), u(i)) — the
stage-wise structure fatrop and the HPIPM SQP exploit.  The same state carries the set-point
rate cost and rate limits of the flight designs (Δs = s − s_prev,
:mod:`thrust_nmpc.certificates.flight`).  Dead times of whole samples are the controller's
``delay_steps`` (its own queue), not this model's.

**Discretisation over one sample** Δt, the set-points held constant:

* each channel exactly: it is linear, so its state and output at any t are an exact affine
  function of its state at t_k, s_prev and s (:func:`channel_maps`, the matrix exponential of the
  channel's system; first order: y(t) = λ(t) y(0) + (1 − λ(t)) k s with λ = e^{−t/τ});
* (p, v) by the classical RK4 on a grid that has the dead times as breakpoints (each piece
  between breakpoints gets ⌈``substeps``·length/Δt⌉ substeps, at least one), the channel outputs
  taken from their exact solution at the RK4 stage times.  As v̇ does not depend on (p, v), RK4 is
  then a quadrature: per substep of length h ending at t_e, v += h/6 (a(t) + 4 a(t+h/2) + a(t+h))
  (Simpson's rule) and p += h v + h²/6 (a(t) + 2 a(t+h/2)).  Unrolled (:class:`Discretisation`):

      p⁺ = p + Δt v + Σ_n c_n (a_n + d),    v⁺ = v + Σ_n b_n (a_n + d),

  a_n = a_ψ(y(t_n)) at the nodes t_n, c_n, b_n >= 0, Σ b_n = Δt and Σ c_n = Δt²/2, exact when a(t)
  is a polynomial of degree <= 2 in t on each piece (<= 3 for v).  Without dead times the grid is
  the uniform one of ``substeps`` substeps.  With every τ = 0 and every gain 1 the step is (1)
  exactly (tested).

**State layout** (:class:`Layout`): x = [x, y, z, vx, vy, vz, φ, θ, (T), (φ̇, θ̇), (T_prev, φ_prev,
θ_prev), (d_x, d_y, d_z)]; the inputs are the set-points u = [T_c, φ_c, θ_c] (bounded by U (4)).

**Steady state** (the offset-free target): the set-point s_s that holds the vehicle still against a
bias d gives a_ψ(y_s) + d = 0, i.e. y_s is the feedback-linearisation map (22) at the virtual
acceleration −d (:func:`steady_state_terms`), s_s = y_s / k, rates 0 and s_prev = s_s.

Parameter table (vehicle file ``[inner_loop]``, or a flight design's ``[inner_loop]`` over it):

==============  =======  ======================================================================
key             default  meaning
==============  =======  ======================================================================
order           1        roll/pitch response: 1 (first-order lag τ) or 2 (ω_n, ζ)
tau_roll        0.13     roll time constant τ_φ [s] (order 1; Crazyflie 2.x: 63 % in 0.12-0.15 s)
tau_pitch       0.13     pitch time constant τ_θ [s] (order 1)
omega_roll      (none)   roll natural frequency ω_φ [rad/s] (order 2: required)
omega_pitch     (none)   pitch natural frequency ω_θ [rad/s] (order 2: required)
zeta_roll       1.0      roll damping ratio ζ_φ (order 2)
zeta_pitch      1.0      pitch damping ratio ζ_θ (order 2)
gain_roll       1.0      steady-state gain k_φ of roll / roll set-point (one identified model: 0.92)
gain_pitch      1.0      k_θ
tau_thrust      0.1      motor (thrust) time constant τ_T [s] (0.07-0.14 s); 0 = no thrust state
gain_thrust     1.0      k_T = thrust produced / thrust commanded (a thrust-coefficient error)
delay_attitude  0.0      dead time L of roll and pitch [s], 0 <= L < Δt
delay_thrust    0.0      dead time of the thrust [s], 0 <= L < Δt
substeps        2        RK4 substeps per sample (>= 1)
==============  =======  ======================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np
import scipy.linalg

from .. import checks
from ..errors import ParameterError
from .dynamics import acceleration
from .local_controller import feedback_law_terms

ORDERS = (1, 2)
#: the three channels, in the order of the set-points s = (T_c, φ_c, θ_c)
CHANNELS = ("thrust", "roll", "pitch")


def hover_jacobian(g: float) -> np.ndarray:
    """∂a_0/∂(T, φ, θ) of (3) at hover (g, 0, 0), yaw ψ = 0 (rows a_x, a_y, a_z): a ≈ (g θ, −g φ, ΔT)."""
    return np.array([[0.0, 0.0, g], [0.0, -g, 0.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class InnerLoop:
    """The inner loop's responses (module doc for the parameter table)."""

    tau_roll: float = 0.13
    tau_pitch: float = 0.13
    gain_roll: float = 1.0
    gain_pitch: float = 1.0
    tau_thrust: float = 0.1
    gain_thrust: float = 1.0
    substeps: int = 2
    order: int = 1
    zeta_roll: float = 1.0
    zeta_pitch: float = 1.0
    omega_roll: float = 0.0
    omega_pitch: float = 0.0
    delay_attitude: float = 0.0
    delay_thrust: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            name, v = f"inner_loop.{f.name}", getattr(self, f.name)
            if f.name == "substeps":
                v = checks.integer(name, v, low=1)
            elif f.name == "order":
                v = checks.integer(name, v, low=1, high=2)
            elif f.name.startswith("gain") or f.name.startswith("zeta"):
                v = checks.number(name, v, low=0.0, low_open=True)
            else:                                      # tau, omega, delay: >= 0
                v = checks.number(name, v, low=0.0)
            object.__setattr__(self, f.name, v)
        if self.order == 2:
            for axis in ("roll", "pitch"):
                if not getattr(self, f"omega_{axis}") > 0:
                    raise ParameterError(f"inner_loop.omega_{axis}={getattr(self, f'omega_{axis}')!r}: order = 2 "
                                         f"needs the {axis} natural frequency > 0 [rad/s] (and zeta_{axis})")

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
    def rates(self) -> bool:
        """Roll and pitch are second order: their rates are states."""
        return self.order == 2

    @property
    def delayed(self) -> bool:
        """A dead time in some channel (the model then carries the previous set-point)."""
        return self.delay_attitude > 0 or self.delay_thrust > 0

    @property
    def gains(self) -> np.ndarray:
        """(k_T, k_φ, k_θ): steady-state output / set-point of the three channels."""
        return np.array([self.gain_thrust, self.gain_roll, self.gain_pitch])

    @property
    def taus(self) -> np.ndarray:
        """(τ_T, τ_φ, τ_θ) (the roll/pitch ones are used with ``order = 1`` only)."""
        return np.array([self.tau_thrust, self.tau_roll, self.tau_pitch])

    @property
    def delays(self) -> np.ndarray:
        """(L_T, L_φ, L_θ): the dead times of the channels."""
        return np.array([self.delay_thrust, self.delay_attitude, self.delay_attitude])

    def system(self, channel: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(A, B, C, D) of channel 0 (thrust), 1 (roll), 2 (pitch): ξ̇ = Aξ + B u, y = Cξ + D u
        (module doc); an instantaneous channel (τ = 0) has no state (A is 0 × 0, D = k)."""
        k = float(self.gains[channel])
        if channel > 0 and self.order == 2:
            w = self.omega_roll if channel == 1 else self.omega_pitch
            z = self.zeta_roll if channel == 1 else self.zeta_pitch
            return (np.array([[0.0, 1.0], [-w * w, -2 * z * w]]), np.array([0.0, k * w * w]),
                    np.array([1.0, 0.0]), 0.0)
        tau = float(self.taus[channel])
        if tau == 0:
            return np.zeros((0, 0)), np.zeros(0), np.zeros(0), k
        return np.array([[-1 / tau]]), np.array([k / tau]), np.array([1.0]), 0.0

    def step_response(self, channel: int, t) -> np.ndarray:
        """y(t) / k of channel ``channel`` after a unit step of its set-point at t = 0 from rest
        (dead time included; exact)."""
        A, B, C, D = self.system(channel)
        k = float(self.gains[channel])
        L = float(self.delays[channel])
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros_like(t)
        for i, ti in enumerate(t):
            h = ti - L
            if h < 0:
                continue
            if A.size == 0:
                out[i] = D / k
            else:
                _, Bd = propagation(A, B, h)
                out[i] = float(C @ Bd) / k
        return out

    def rise_time(self, channel: int, fraction: float = 1 - math.exp(-1), resolution: float = 1e-5) -> float:
        """The first time the unit step response reaches ``fraction`` (default 63.2 %) [s], to
        ``resolution`` (dead time included; inf if never within 20 time constants)."""
        A, B, C, D = self.system(channel)
        L = float(self.delays[channel])
        if A.size == 0:
            return L
        k = float(self.gains[channel])
        Ad, Bd = propagation(A, B, resolution)
        n = int(math.ceil(20.0 / max(1e-9, -max(np.linalg.eigvals(A).real)) / resolution))
        xi = np.zeros(A.shape[0])
        for i in range(1, n + 1):                      # exact recursion on a uniform grid
            xi_next = Ad @ xi + Bd
            if float(C @ xi_next) / k >= fraction:     # linear interpolation inside the last step
                y0, y1 = float(C @ xi) / k, float(C @ xi_next) / k
                return L + resolution * (i - 1 + (fraction - y0) / (y1 - y0))
            xi = xi_next
        return float("inf")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def propagation(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{Ah}, ∫_0^h e^{As} ds B) of ξ̇ = Aξ + Bu over h with u constant (exact; closed form for a
    first-order lag, the matrix exponential otherwise)."""
    n = A.shape[0]
    if n == 1:
        lam = math.exp(A[0, 0] * h)
        return np.array([[lam]]), np.array([(1 - lam) * (B[0] / -A[0, 0])])
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n]


def lag_factor(tau: float, t) -> np.ndarray:
    """λ(t) = e^{−t/τ} of a first-order lag; τ = 0: 0 (the right limit, also at t = 0)."""
    t = np.asarray(t, float)
    return np.exp(-t / tau) if tau > 0 else np.zeros_like(t)


@dataclass(frozen=True)
class Layout:
    """Which states the model carries: the thrust lag (``thrust``), the roll/pitch rates of a
    second-order response (``rates``), the previous set-point (``setpoint``: dead times, rate
    costs and rate limits) and the bias d (``disturbance``); module doc for the order."""

    thrust: bool = True
    disturbance: bool = False
    rates: bool = False
    setpoint: bool = False

    @classmethod
    def of(cls, loop: InnerLoop, disturbance: bool = False, setpoint: bool = False) -> "Layout":
        """The layout a loop needs: its thrust state and rates; the previous set-point when asked
        for or when the loop has a dead time."""
        return cls(thrust=loop.thrust_state, disturbance=bool(disturbance), rates=loop.rates,
                   setpoint=bool(setpoint) or loop.delayed)

    @property
    def n_physical(self) -> int:
        """States of the vehicle that the stage cost weighs: p, v, φ, θ, (T), (φ̇, θ̇)."""
        return 8 + int(self.thrust) + 2 * int(self.rates)

    @property
    def nz(self) -> int:
        """States that the controller steers: the physical ones and the previous set-point."""
        return self.n_physical + 3 * int(self.setpoint)

    @property
    def nx(self) -> int:
        return self.nz + 3 * int(self.disturbance)

    @property
    def i_thrust(self) -> int | None:
        return 8 if self.thrust else None

    @property
    def i_rates(self) -> slice | None:
        """φ̇, θ̇ (second-order roll/pitch)."""
        i = 8 + int(self.thrust)
        return slice(i, i + 2) if self.rates else None

    @property
    def i_setpoint(self) -> slice | None:
        """s_prev = (T_prev, φ_prev, θ_prev), the set-point sent one sample earlier."""
        return slice(self.n_physical, self.n_physical + 3) if self.setpoint else None

    @property
    def i_disturbance(self) -> slice | None:
        return slice(self.nz, self.nz + 3) if self.disturbance else None

    @property
    def lag_indices(self) -> tuple[int, ...]:
        """Indices of the inner-loop outputs φ, θ, [T] (what a measured attitude gives)."""
        return (6, 7, 8) if self.thrust else (6, 7)

    def channel_states(self, channel: int) -> tuple[int, ...]:
        """The state indices of channel 0 (thrust: (T) or none), 1 (roll: φ (, φ̇)), 2 (pitch)."""
        if channel == 0:
            return (8,) if self.thrust else ()
        rate = () if not self.rates else (self.i_rates.start + channel - 1,)
        return (5 + channel,) + rate

    @property
    def state_names(self) -> tuple[str, ...]:
        return (("x", "y", "z", "vx", "vy", "vz", "phi", "theta") + (("T",) if self.thrust else ())
                + (("phi_rate", "theta_rate") if self.rates else ())
                + (("T_prev", "phi_prev", "theta_prev") if self.setpoint else ())
                + (("d_x", "d_y", "d_z") if self.disturbance else ()))


def channel_maps(loop: InnerLoop, channel: int, n_states: int, times, pieces, dt: float):
    """The exact affine maps of one channel over a sample (module doc): ``Y`` (M, n + 2), the
    coefficients of its output y(t_n) at the nodes on [ξ(0), s_prev, s] (ξ its n layout states),
    and ``F`` (n, n + 2), those of ξ(Δt).  ``pieces[n]`` is the end of node n's piece of the grid
    (the input on a piece ending at or before the dead time L is s_prev, else s).

    An instantaneous channel (τ = 0) has output k·(active input); when the layout still carries a
    state for it (roll or pitch with τ = 0) that state is k·s at the end of the sample."""
    A, B, C, D = loop.system(channel)
    L = float(loop.delays[channel])
    n = n_states
    Y = np.zeros((len(times), n + 2))
    F = np.zeros((n, n + 2))
    if A.size == 0:
        k = D
        for i, b in enumerate(pieces):
            Y[i, n if b <= L + 1e-12 else n + 1] = k
        if n:
            F[0, n + 1] = k
        return Y, F
    if A.shape[0] != n:
        raise ParameterError(f"the layout carries {n} states for the {CHANNELS[channel]} channel; its response has "
                             f"{A.shape[0]}")

    def state_at(t: float) -> np.ndarray:
        """Coefficients of ξ(t) on [ξ(0), s_prev, s] (n, n + 2)."""
        X = np.zeros((n, n + 2))
        t1 = min(t, L)
        Ad, Bd = propagation(A, B, t1)
        X[:, :n], X[:, n] = Ad, Bd
        if t > L:
            Ad, Bd = propagation(A, B, t - L)
            X = Ad @ X
            X[:, n + 1] += Bd
        return X

    for i, t in enumerate(times):
        Y[i] = C @ state_at(float(t))
    F[:] = state_at(dt)
    return Y, F


@dataclass(frozen=True, eq=False)
class Discretisation:
    """The coefficients of one sample of the model (module doc): node times ``t`` (M,), quadrature
    weights ``c`` (position) and ``b`` (velocity) (M,), and per channel (thrust, roll, pitch) the
    exact maps ``Y[c]`` (M, n_c + 2) of its output at the nodes and ``F[c]`` (n_c, n_c + 2) of its
    states over the sample, on [its states at t_k, s_prev_c, s_c] (:func:`channel_maps`)."""

    t: np.ndarray
    c: np.ndarray
    b: np.ndarray
    Y: tuple
    F: tuple

    @classmethod
    def of(cls, loop: InnerLoop, dt: float, layout: Layout) -> "Discretisation":
        for c, key in ((0, "delay_thrust"), (1, "delay_attitude")):
            L = float(loop.delays[c])
            if L >= dt:
                raise ParameterError(f"inner_loop.{key}={L:g} s must be < Δt = {dt:g} s (the model takes dead times "
                                     f"shorter than a sample; whole samples are the controller's delay_steps)")
        if loop.delayed and not layout.setpoint:
            raise ParameterError("the inner loop has a dead time: the layout must carry the previous set-point "
                                 "(Layout.of(loop, ...))")
        if loop.rates != layout.rates:
            raise ParameterError(f"inner_loop.order={loop.order} and the layout's rates={layout.rates} disagree")
        if not layout.thrust and loop.tau_thrust > 0:
            pass                                        # the thrust follows k_T T_c at once (a layout choice)
        breaks = sorted({0.0, float(dt)} | {float(L) for L in loop.delays if 0 < L < dt})
        t, piece_end, c, b = [], [], [], []
        for a, e in zip(breaks[:-1], breaks[1:]):
            n = max(1, math.ceil(loop.substeps * (e - a) / dt - 1e-9))
            h = (e - a) / n
            base = len(t)
            t += [a + j * h / 2 for j in range(2 * n + 1)]
            piece_end += [e] * (2 * n + 1)
            c += [0.0] * (2 * n + 1)
            b += [0.0] * (2 * n + 1)
            for i in range(n):                          # substep i: nodes 2i, 2i+1, 2i+2 of the piece
                t_end = a + (i + 1) * h
                for node, wv, wp in ((2 * i, 1 / 6, 1 / 6), (2 * i + 1, 4 / 6, 2 / 6), (2 * i + 2, 1 / 6, 0.0)):
                    b[base + node] += h * wv
                    c[base + node] += h * h * wp + h * wv * (dt - t_end)
        t = np.array(t)
        Y, F = [], []
        for ch in range(3):
            nst = len(layout.channel_states(ch))
            if ch == 0 and not layout.thrust:
                loop_ch = InnerLoop(**{**loop.to_dict(), "tau_thrust": 0.0})
            else:
                loop_ch = loop
            y, f = channel_maps(loop_ch, ch, nst, t, piece_end, dt)
            if not layout.setpoint and np.any(y[:, nst] != 0):
                raise ParameterError("a dead time needs the previous set-point in the layout")
            Y.append(y)
            F.append(f)
        return cls(t, np.array(c), np.array(b), tuple(Y), tuple(F))


def _lin(*pairs):
    """Σ a_i x_i over the pairs (a_i, x_i) with a_i != 0 (numpy arrays or Pyomo terms)."""
    terms = [a * x if a != 1.0 else x for a, x in pairs if a != 0.0]
    if not terms:
        return 0.0
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def _channel_terms(x, s, layout: Layout, ch: int) -> list:
    """[ξ_c(0)..., s_prev_c, s_c]: the terms a channel's maps multiply (s_prev 0 without the state)."""
    sp = x[layout.i_setpoint.start + ch] if layout.setpoint else 0.0
    return [x[j] for j in layout.channel_states(ch)] + [sp, s[ch]]


def node_outputs(x, s, loop: InnerLoop, layout: Layout, disc: Discretisation) -> list[tuple]:
    """(T, φ, θ) of the inner loop at each node t_n, from the state x (a sequence of nx terms) and
    the set-points s = (T_c, φ_c, θ_c) (:class:`Discretisation`)."""
    terms = [_channel_terms(x, s, layout, ch) for ch in range(3)]
    out = []
    for n in range(len(disc.t)):
        out.append(tuple(_lin(*[(float(a), v) for a, v in zip(disc.Y[ch][n], terms[ch])]) for ch in range(3)))
    return out


def node_accelerations(x, s, psi, loop: InnerLoop, layout: Layout, disc: Discretisation, g: float,
                       sin: Callable = np.sin, cos: Callable = np.cos) -> list[tuple]:
    """a_ψ(y(t_n)) of (3) at every node (without the bias d): a list of (a_x, a_y, a_z)."""
    return [acceleration(T, phi, th, psi, g, sin=sin, cos=cos) for T, phi, th in node_outputs(x, s, loop, layout, disc)]


def step_from_accelerations(x, s, acc, loop: InnerLoop, layout: Layout, disc: Discretisation) -> list:
    """x⁺ of one sample (module doc) from the node accelerations ``acc`` (:func:`node_accelerations`)."""
    d = [x[layout.nz + q] for q in range(3)] if layout.disturbance else None
    dt = float(disc.t[-1])
    out = [None] * layout.nx
    for q in range(3):                                 # p⁺ = p + Δt v + Σ c_n (a_n + d)
        out[q] = _lin((1.0, x[q]), (dt, x[3 + q]), *[(float(c), a[q]) for c, a in zip(disc.c, acc)],
                      *([(dt * dt / 2, d[q])] if d is not None else []))
    for q in range(3):                                 # v⁺ = v + Σ b_n (a_n + d)
        out[3 + q] = _lin((1.0, x[3 + q]), *[(float(b), a[q]) for b, a in zip(disc.b, acc)],
                          *([(dt, d[q])] if d is not None else []))
    for ch in range(3):                                # the channels, exactly
        terms = _channel_terms(x, s, layout, ch)
        for row, j in zip(disc.F[ch], layout.channel_states(ch)):
            out[j] = _lin(*[(float(a), v) for a, v in zip(row, terms)])
    if layout.setpoint:                                # s_prev⁺ = s
        for ch in range(3):
            out[layout.i_setpoint.start + ch] = s[ch]
    if d is not None:
        out[layout.nz:layout.nz + 3] = d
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
    """One sample of the steered part z = (p, v, φ, θ, [T], [φ̇, θ̇], [s_prev]) at yaw ψ = 0 in the
    affine-plus-nonlinear form the certificates use (:mod:`thrust_nmpc.certificates.flight`):

        z⁺ = A0 z + B0 s + Σ_n W_n a_0(y_n),     y_n = Mz_n z + Ms_n s,

    with a_0 of (3) at ψ = 0 (it includes −g e_z).  ``A``, ``B`` are the linearisation at hover
    (z_e, s_e): A = A0 + Σ W_n J Mz_n, B = B0 + Σ W_n J Ms_n with J = :func:`hover_jacobian`."""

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
    layout = Layout(thrust=layout.thrust, disturbance=False, rates=layout.rates, setpoint=layout.setpoint)
    disc = Discretisation.of(loop, dt, layout)
    nz = layout.nz
    M = len(disc.t)
    A0 = np.eye(nz)
    A0[:3, 3:6] = dt * np.eye(3)
    B0 = np.zeros((nz, 3))
    Mz = np.zeros((M, 3, nz))
    Ms = np.zeros((M, 3, 3))
    sp = layout.i_setpoint
    for ch in range(3):
        idx = list(layout.channel_states(ch))
        n = len(idx)
        for row, j in zip(disc.F[ch], idx):
            A0[j, :] = 0.0
            A0[j, idx] = row[:n]
            if sp is not None:
                A0[j, sp.start + ch] = row[n]
            B0[j, ch] = row[n + 1]
        Mz[:, ch, idx] = disc.Y[ch][:, :n]
        if sp is not None:
            Mz[:, ch, sp.start + ch] = disc.Y[ch][:, n]
        Ms[:, ch, ch] = disc.Y[ch][:, n + 1]
    if sp is not None:
        A0[sp, :] = 0.0
        B0[sp, :] = np.eye(3)
    W = np.zeros((M, nz, 3))
    for n in range(M):
        W[n, :3, :] = disc.c[n] * np.eye(3)
        W[n, 3:6, :] = disc.b[n] * np.eye(3)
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
    (none without ``layout.disturbance``): p = 0, v = 0, channel outputs y_s
    (:func:`steady_state_terms`), rates 0, previous set-point s_s.  Position and velocity
    deviations are rotated by −ψ (the yaw frame, where the dynamics do not depend on ψ:
    a_ψ = R_z(ψ) a_0); the bias has deviation 0 (its target is itself)."""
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
    if layout.rates:
        e.extend([x[layout.i_rates.start], x[layout.i_rates.start + 1]])
    if layout.setpoint:
        e.extend([x[layout.i_setpoint.start + ch] - s_s[ch] for ch in range(3)])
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


@dataclass(frozen=True, eq=False)
class AffineStep:
    """:func:`step_terms` in matrix form, for fast numpy steps (the estimator, the prediction
    through the queue and the warm start call it every sample): the node outputs
    y_n = Yx_n x + Ys_n s and x⁺ = Ax x + Bs s + Σ_n Wn_n a_ψ(y_n), the matrices read off
    :func:`node_outputs` and :func:`step_from_accelerations` themselves (which are linear in
    (x, s, a)), so both forms are one definition; they agree to round-off (tested)."""

    Ax: np.ndarray      # (nx, nx)
    Bs: np.ndarray      # (nx, 3)
    Wn: np.ndarray      # (M, nx, 3)
    Yx: np.ndarray      # (M, 3, nx)
    Ys: np.ndarray      # (M, 3, 3)
    g: float

    @classmethod
    def of(cls, loop: InnerLoop, layout: Layout, disc: Discretisation, g: float) -> "AffineStep":
        nx, M = layout.nx, len(disc.t)
        nb = nx + 3 + 3 * M
        E = np.eye(nb)
        x, s = list(E[:nx]), list(E[nx:nx + 3])
        acc = [tuple(E[nx + 3 + 3 * n + q] for q in range(3)) for n in range(M)]
        rows = lambda terms: np.stack([np.asarray(t, float) + np.zeros(nb) for t in terms])  # noqa: E731
        L = rows(step_from_accelerations(x, s, acc, loop, layout, disc))
        Y = np.stack([rows(y) for y in node_outputs(x, s, loop, layout, disc)])          # (M, 3, nb)
        Wn = np.stack([L[:, nx + 3 + 3 * n: nx + 6 + 3 * n] for n in range(M)])
        return cls(L[:, :nx], L[:, nx:nx + 3], Wn, Y[:, :, :nx], Y[:, :, nx:nx + 3], float(g))

    def __call__(self, x, u, psi) -> np.ndarray:
        """x⁺ (..., nx) from x (..., nx), u (..., 3) and ψ (...)."""
        x, u = np.asarray(x, float), np.asarray(u, float)
        y = np.einsum("mij,...j->...mi", self.Yx, x) + np.einsum("mij,...j->...mi", self.Ys, u)   # (..., M, 3)
        psi = np.asarray(psi, float)[..., None]
        ax, ay, az = acceleration(y[..., 0], y[..., 1], y[..., 2], psi, self.g)
        a = np.stack(np.broadcast_arrays(ax, ay, az), axis=-1)                                 # (..., M, 3)
        return x @ self.Ax.T + u @ self.Bs.T + np.einsum("mij,...mj->...i", self.Wn, a)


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
    psi = np.asarray(psi, float)
    if layout.disturbance:
        d = np.asarray(d, float)
        x = np.zeros(np.broadcast_shapes(d.shape[:-1], psi.shape) + (layout.nx,))
        x[..., layout.i_disturbance] = d
        y_s, s_s = steady_state_terms(np.moveaxis(d, -1, 0), psi, g, loop)
    else:
        x = np.zeros(psi.shape + (layout.nx,))
        y_s = hover_outputs(g)
        s_s = tuple(y_s[i] / loop.gains[i] for i in range(3))
    x[..., 6], x[..., 7] = y_s[1], y_s[2]
    if layout.thrust:
        x[..., 8] = y_s[0]
    if layout.setpoint:
        for ch in range(3):
            x[..., layout.i_setpoint.start + ch] = s_s[ch]
    return x

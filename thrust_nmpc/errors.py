"""Exceptions raised by thrust_nmpc.  Every message names the parameter, its value and the
condition it broke."""


class ThrustNMPCError(Exception):
    """Base class of the package's errors."""


class ParameterError(ThrustNMPCError, ValueError):
    """A parameter has the wrong shape or type, is not finite, or breaks a condition of the paper."""


class CertificateError(ThrustNMPCError):
    """A stability certificate cannot be issued: a condition of Propositions 1-4 fails."""


class SolveError(ThrustNMPCError):
    """An optimisation did not terminate successfully (the solution is not used), or a solver is
    not available."""


class SimulationError(ThrustNMPCError):
    """A simulated plant could not advance (e.g. its integrator failed)."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a long computation.  ``partial`` holds what was computed before it (e.g. the
    :class:`~thrust_nmpc.simulation.closed_loop.ClosedLoopResult` up to the interrupted step), so
    that the caller can keep it; it is a :class:`KeyboardInterrupt`, so it stops everything."""

    def __init__(self, message: str = "interrupted", partial=None):
        super().__init__(message)
        self.partial = partial

"""thrust_nmpc: certified NMPC for translational thrust-propelled vehicle dynamics.

Reference implementation of N. T. Nguyen, I. Prodan, L. Lefevre, *Stability guarantees for
translational thrust-propelled vehicles dynamics through NMPC designs*.  Equation numbers in
docstrings, e.g. "(22)", refer to that paper.

Layers (subpackages): :mod:`.model` (vehicle, dynamics (1)-(3), u_loc (22)-(26), costs),
:mod:`.certificates` (Propositions 1-4, Procedures 1-2, audit, Section V, horizon certificates;
numpy/scipy only), :mod:`.nmpc` (problem, Pyomo model factory, solve paths, the
:class:`Controller`), :mod:`.simulation` (plants, closed loops, metrics, robustness), :mod:`.io`
(design, vehicle and scenario files; packaged data), :mod:`.analysis` (analyses that solve),
:mod:`.reports` (tables, figures) and :mod:`.cli`.

The names below are imported lazily: ``import thrust_nmpc`` loads no Pyomo module.
"""

from ._lazy import lazy_exports

_EXPORTS = {
    "Controller": ".nmpc.controller", "StepInfo": ".nmpc.controller",
    "ControllerSettings": ".nmpc.settings",
    "NMPCProblem": ".nmpc.problem", "StateConstraints": ".nmpc.problem",
    "NMPCSolver": ".nmpc.solver", "SolveResult": ".nmpc.result",
    "Vehicle": ".model.vehicle", "FeedbackGains": ".model.local_controller",
    "ControllerSpec": ".certificates.design", "Design": ".certificates.design", "certify": ".certificates.design",
    "design": ".certificates.design", "procedure_1": ".certificates.design", "procedure_2": ".certificates.design",
    "audit_design": ".certificates.audit", "horizon_certificate": ".certificates.horizon",
    "FlightSpec": ".certificates.flight", "FlightDesign": ".certificates.flight", "certify_flight": ".certificates.flight",
    "InnerLoop": ".model.inner_loop",
    "load_spec": ".io.designs", "load_vehicle": ".io.designs", "load_scenario": ".io.scenario_files",
    "Scenario": ".simulation.scenario", "Plant": ".simulation.plant", "PlantSettings": ".simulation.plant",
    "RunOptions": ".simulation.closed_loop", "ClosedLoopResult": ".simulation.closed_loop",
    "run_closed_loop": ".simulation.closed_loop",
    "ThrustNMPCError": ".errors", "ParameterError": ".errors", "CertificateError": ".errors",
    "SolveError": ".errors", "SimulationError": ".errors", "RunInterrupted": ".errors",
}
__all__ = list(_EXPORTS)
__version__ = "0.2.0"
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


def _read_controller_file(path):
    """The io layer's reader of scenario and design files, for ``Controller.from_file``
    (:mod:`.nmpc.controller_files`: the NMPC layer does not import the io layer)."""
    from .io.scenario_files import load_controller_config
    return load_controller_config(path)


from .nmpc import controller_files as _controller_files  # noqa: E402  (after the lazy facade)

_controller_files.set_reader(_read_controller_file)

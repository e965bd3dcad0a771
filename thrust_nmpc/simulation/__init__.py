"""Simulation: plants and the plant protocol (:mod:`.plant`; rotorpy :mod:`.rotorpy_plant`, a
firmware-style Crazyflie :mod:`.firmware_plant`), scenarios (:mod:`.scenario`), the
closed loop (:mod:`.closed_loop`), metrics written once (:mod:`.metrics`) and the robustness sweep
(:mod:`.robustness`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "Plant": ".plant", "PlantSettings": ".plant", "NominalPlant": ".plant", "SimulatedPlant": ".plant",
    "make_plant": ".plant", "zero_mismatch": ".plant", "plant_of_kind": ".plant", "PLANT_KINDS": ".plant",
    "RotorpyPlant": ".rotorpy_plant", "inner_loop_log": ".rotorpy_plant", "FirmwarePlant": ".firmware_plant",
    "second_order_omega": ".plant", "second_order_t63": ".plant",
    "Scenario": ".scenario",
    "RunOptions": ".closed_loop", "ClosedLoopResult": ".closed_loop", "run_closed_loop": ".closed_loop",
    "STATE_COLUMNS": ".closed_loop", "INPUT_COLUMNS": ".closed_loop",
    "convergence_time": ".metrics", "residual_amplitude": ".metrics", "realtime_report": ".metrics",
    "input_violation": ".metrics", "assess": ".metrics", "tail_max_position": ".metrics",
    "setpoint_reversals": ".metrics", "setpoint_rate_rms": ".metrics",
    "robustness_sweep": ".robustness", "DEFAULT_GRID": ".robustness",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

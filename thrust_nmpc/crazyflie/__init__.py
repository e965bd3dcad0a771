"""The Crazyflie side of a flight from the station computer: the units and signs between the model
and the firmware (:mod:`.conventions`), the vehicle file's ``[crazyflie]`` table and its thrust map
(:mod:`.config`), the firmware's CRTP wire format (:mod:`.firmware`), the log blocks and how they
become a measurement (:mod:`.log_blocks`), the link interface (:mod:`.link`) and its carriers: cflib
(:mod:`.cflib_link`), the simulated Crazyflie (:mod:`.simulator`, :mod:`.sim_link`) and the
firmware emulated at the CRTP level for cflib (:mod:`.emulator`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "ThrustMap": ".config", "CrazyflieConfig": ".config", "load_crazyflie_config": ".config",
    "legacy_setpoint": ".conventions", "state_from_estimate": ".conventions", "attitude_from_estimate": ".conventions",
    "yaw_rate_hold": ".conventions",
    "LogBlock": ".log_blocks", "split_blocks": ".log_blocks", "SampleAssembler": ".log_blocks",
    "STATE_VARIABLES": ".log_blocks",
    "CrazyflieLink": ".link", "LinkError": ".link",
    "CflibLink": ".cflib_link", "require_cflib": ".cflib_link",
    "SimulatedCrazyflie": ".simulator", "SimParams": ".simulator", "SimFault": ".simulator",
    "SimulatedLink": ".sim_link", "LinkQuality": ".sim_link",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

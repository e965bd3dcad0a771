"""Input: design, vehicle and scenario files (TOML with ``base`` inheritance), the packaged data
(:mod:`.resources`) and the scenario files and the registry of their names (:mod:`.scenario_files`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "read_toml": ".toml_files",
    "data_dir": ".resources", "packaged_file": ".resources", "packaged_names": ".resources",
    "load_spec": ".designs", "spec_from_dict": ".designs", "load_vehicle": ".designs",
    "vehicle_from_dict": ".designs", "paper_values": ".designs", "flight_spec_from_dict": ".designs",
    "load_inner_loop": ".designs",
    "load_scenario": ".scenario_files", "load_controller_config": ".scenario_files",
    "scenario_path": ".scenario_files", "packaged_scenarios": ".scenario_files", "given_settings": ".scenario_files",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

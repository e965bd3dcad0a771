"""The former name of :mod:`thrust_nmpc.io.scenario_files` (reading scenario files and the
registry of scenario names), kept so that code importing ``thrust_nmpc.io.scenarios`` keeps
working; new code imports :mod:`thrust_nmpc.io.scenario_files` or the names re-exported by
:mod:`thrust_nmpc.io`."""

from .scenario_files import (CONTROLLERS, EXPERIMENT, EXPERIMENT_PAPER, NOMINAL, PAPER_RUN_KEYS,  # noqa: F401
                             SCENARIO_KEYS, given_settings, load_controller_config, load_scenario,
                             packaged_scenarios, scenario_path)

__all__ = ["CONTROLLERS", "EXPERIMENT", "EXPERIMENT_PAPER", "NOMINAL", "PAPER_RUN_KEYS", "SCENARIO_KEYS",
           "given_settings", "load_controller_config", "load_scenario", "packaged_scenarios", "scenario_path"]

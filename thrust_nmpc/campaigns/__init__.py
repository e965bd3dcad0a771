"""Campaigns: many independent tasks (feasibility solves, closed loops, sweep points), each a pure
function of picklable data with a stable key, run on Dask distributed (:mod:`.engine`), streamed
to Parquet and resumable (:mod:`.store`); the robustness sweep (:mod:`.sweep`) and Monte-Carlo
closed loops (:mod:`.montecarlo`) as campaigns.  ``import thrust_nmpc.campaigns`` loads no Dask."""

from .._lazy import lazy_exports

_EXPORTS = {
    "Task": ".engine", "Campaign": ".engine", "Progress": ".engine", "CampaignResult": ".engine",
    "run_campaign": ".engine", "connect": ".engine", "probe_scheduler": ".engine",
    "sweep_campaign": ".sweep", "run_sweep": ".sweep", "montecarlo_campaign": ".montecarlo",
    "CampaignStore": ".store",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

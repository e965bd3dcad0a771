"""Reports: the paper's tables recomputed (:mod:`.tables`), one Markdown writer (:mod:`.markdown`),
the figures (:mod:`.figures`), the certificate text (:mod:`.certificate`) and the flight
robustness matrix's heat map and report (:mod:`.robustness`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "markdown": ".markdown",
    "certificate_text": ".certificate", "verdict": ".certificate",
    "table_i": ".tables", "table_ii": ".tables", "table_ii_linear": ".tables", "table_v_row": ".tables",
    "table_v_markdown": ".tables",
    "heatmap": ".robustness", "matrix_markdown": ".robustness",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

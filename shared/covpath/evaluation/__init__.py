"""The paper's evaluation (section III; docs/design.md 2.9): every planner x band on the same random pairs.

Pairs: seeded (``numpy.random.default_rng(seed)``), start and goal uniform over the map's area (grid
coordinates between the first and last pixel centres), both feasible at their lowest feasible
altitude, at least ``min_distance_m`` (100 m) apart, and joined by a feasible corridor (a pair whose
line crosses an obstacle above the ceiling is drawn again, so every planner plans every pair). Each
path starts and ends at the lowest feasible altitude of its endpoints.

Planner variants: ``straight``, ``agl22``, ``caastar`` (``allow_backward=False``, the paper's),
``caastar_backward`` (``allow_backward=True``) and ``och``, all with their default parameters.

Aggregates over all pairs of a variant and band (the paper's way: the SINR logged along every path):

- mean SINR: mean over all nodes of all paths (dB); SINR CDF: over the same nodes;
- outage probability: outage nodes / nodes, over all paths;
- mean outage length: mean over all outages of all paths (:mod:`covpath.metrics` defines a run's
  length); outage-length CDF: over the same outages;
- normalised path length: mean path length / mean ``straight`` path length (the paper: "first
  averaged and afterwards normalised"); the mean of the per-pair ratios is reported beside it.

Every plan goes through :func:`covpath.planning.run_planner`, the planning entry of the API.
:func:`write_report` writes the tables (Markdown and CSV, with the paper's numbers side by side),
the figures (PNG) and the per-pair data to a folder.

The package: :mod:`~covpath.evaluation.run` (pairs, variants, :func:`evaluate`),
:mod:`~covpath.evaluation.report` (tables, figures) and :mod:`~covpath.evaluation.pareto` (the ``w``
sweep).
"""

from covpath.evaluation.pareto import PARETO_WEIGHTS, pareto_variants, write_pareto
from covpath.evaluation.report import PAPER, PAPER_BANDS, table_rows, write_report
from covpath.evaluation.run import (
    HIST_BIN_DB,
    HIST_HI_DB,
    HIST_LO_DB,
    OPTIONAL_VARIANTS,
    VARIANTS,
    Evaluation,
    PairGeometry,
    Variant,
    evaluate,
    hist_edges,
    iter_pairs,
    pair_geometry,
    sample_pairs,
    variant_by_name,
)

__all__ = [
    "HIST_BIN_DB",
    "HIST_HI_DB",
    "HIST_LO_DB",
    "OPTIONAL_VARIANTS",
    "PAPER",
    "PAPER_BANDS",
    "PARETO_WEIGHTS",
    "VARIANTS",
    "Evaluation",
    "PairGeometry",
    "Variant",
    "evaluate",
    "hist_edges",
    "iter_pairs",
    "pair_geometry",
    "pareto_variants",
    "sample_pairs",
    "table_rows",
    "variant_by_name",
    "write_pareto",
    "write_report",
]

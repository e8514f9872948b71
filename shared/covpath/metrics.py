"""Per-path link metrics (the paper, section III; docs/design.md 2.9).

A path is a sequence of nodes with an SINR (dB) and a serving cell each, and the lengths (m) of the
segments between consecutive nodes.

- mean SINR: the mean of the nodes' dB values (each node counts once, as the paper logs the SINR at
  each step of the path).
- outage: a node with ``SINR <= -6 dB`` (:data:`OUTAGE_DB`, the lowest SINR at which LTE keeps a basic
  link); outage probability = outage nodes / nodes.
- outage length: a maximal run of consecutive outage nodes is one outage. Its length is the sum of its
  nodes' *shares* of the path, a node's share being half of the segment before it plus half of the
  segment after it (the stretch of path nearer to it than to its neighbours). The shares of all nodes
  add up to the path length; a run of ``m`` nodes inside a level flight with 1 m steps is ``m`` metres;
  a run at the start or the end of the path gets only half of its outer node's segment.
- path length: the sum of the segment lengths; normalised by the length of the ``straight`` path
  between the same endpoints (the paper's baseline), ``None`` when that is unknown.
- handovers: the number of consecutive node pairs whose serving cells differ.

Example: five nodes 1 m apart, two outages (nodes 1-2, and the last node):

>>> import numpy as np
>>> from covpath.metrics import outage_runs, path_metrics
>>> sinr = np.array([0.0, -7.0, -6.0, 2.0, -9.0])
>>> seg = np.ones(4)
>>> first_last, lengths = outage_runs(sinr, seg)
>>> first_last.tolist(), lengths.tolist()
([[1, 2], [4, 4]], [2.0, 0.5])
>>> m = path_metrics(sinr, np.array([1, 1, 2, 2, 1]), seg, reference_length_m=3.2)
>>> m["outage_probability"], m["mean_outage_length_m"], m["handovers"], m["length_normalised"]
(0.6, 1.25, 2, 1.25)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from covpath._path_kernels import outage_runs as _outage_runs

OUTAGE_DB = -6.0
"""Outage threshold: a node is in outage when its SINR is at or below this, dB."""


def node_shares(segment_lengths: np.ndarray) -> np.ndarray:
    """(n,) each node's share of the path: half of the segment before it plus half of the one after it."""
    seg = np.asarray(segment_lengths, dtype=np.float64)
    share = np.zeros(seg.shape[0] + 1)
    share[:-1] += 0.5 * seg
    share[1:] += 0.5 * seg
    return share


def outage_runs(
    sinr_db: np.ndarray, segment_lengths: np.ndarray, threshold_db: float = OUTAGE_DB
) -> tuple[np.ndarray, np.ndarray]:
    """The outages of a path: ``(first_last, length_m)``.

    ``first_last`` is ``(m, 2)`` int64, the first and last node of each maximal run of nodes with
    ``sinr_db <= threshold_db``; ``length_m`` is ``(m,)``, each run's length (the sum of its nodes'
    shares, see the module docstring).
    """
    sinr = np.ascontiguousarray(sinr_db, dtype=np.float64)
    seg = np.asarray(segment_lengths, dtype=np.float64)
    if seg.shape[0] != max(sinr.shape[0] - 1, 0):
        need = max(sinr.shape[0] - 1, 0)
        raise ValueError(f"{sinr.shape[0]} nodes need {need} segments, got {seg.shape[0]}")
    return _outage_runs(sinr, node_shares(seg), float(threshold_db))


def handovers(serving: np.ndarray) -> int:
    """Number of serving-cell changes between consecutive nodes."""
    s = np.asarray(serving)
    return int(np.count_nonzero(s[1:] != s[:-1])) if s.shape[0] > 1 else 0


def path_metrics(
    sinr_db: np.ndarray,
    serving: np.ndarray,
    segment_lengths: np.ndarray,
    reference_length_m: float | None = None,
    threshold_db: float = OUTAGE_DB,
) -> dict[str, Any]:
    """The metrics of docs/design.md 2.9 as a JSON-ready dict.

    Keys: ``mean_sinr_db``, ``outage_probability``, ``outage_lengths_m`` (list, in path order),
    ``mean_outage_length_m`` (``None`` without outages), ``length_m``, ``length_normalised``
    (``length_m / reference_length_m``; ``None`` without a positive reference), ``handovers``,
    ``n_nodes``.
    """
    sinr = np.asarray(sinr_db, dtype=np.float64)
    n = int(sinr.shape[0])
    if n == 0:
        raise ValueError("a path has at least one node")
    _, runs = outage_runs(sinr, segment_lengths, threshold_db)
    length = float(np.sum(segment_lengths))
    ref = reference_length_m
    return {
        "mean_sinr_db": float(sinr.mean()),
        "outage_probability": float(np.count_nonzero(sinr <= threshold_db) / n),
        "outage_lengths_m": [float(v) for v in runs],
        "mean_outage_length_m": float(runs.mean()) if runs.shape[0] else None,
        "length_m": length,
        "length_normalised": length / ref if ref is not None and ref > 0 else None,
        "handovers": handovers(serving),
        "n_nodes": n,
    }

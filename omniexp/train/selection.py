"""Which greedy evaluation is the best (``trainer.final_policy=best``, the report)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def selection_score(metrics: Mapping[str, Any]) -> float:
    """Lower is better: position error [m] + orientation error [deg] / 100 (1 cm ~ 1 deg),
    infinite for an episode that collides or leaves the map."""
    if metrics["collision"] or metrics["out_of_map"]:
        return math.inf
    return float(metrics["final_position_error"]) + float(metrics["orientation_error_deg"]) / 100

"""Aggregate run folders across seeds: ``python -m omniexp.report <sweep dir or glob>``.

``load_runs`` reads every run folder into one DataFrame (one row per run), ``summarize``
turns it into per-configuration statistics (reusable for ablation views), ``tables`` and
``plots`` render them. See ``docs/report.md``.
"""

from omniexp.report.cli import main
from omniexp.report.load import ReportError, load_runs
from omniexp.report.stats import bootstrap_ci, summarize

__all__ = ["ReportError", "bootstrap_ci", "load_runs", "main", "summarize"]

"""Tables, figures and REPORT.md of one results folder, and SUMMARY.md across folders.

Everything is computed from the folders' files (runs/, eval/, verify/, steps/), never
from wandb. One module per part: data (reading), statistics (intervals), claims
(one record per claim and its verdict rule), tables (Table 1 and the other gain tables, one
record each; Table 2), figures, markdown (REPORT.md) and summary (SUMMARY.md).
"""

from .markdown import write_report
from .summary import write_summary

__all__ = ["write_report", "write_summary"]

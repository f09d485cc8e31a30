"""Tables, figures and REPORT.md of one results folder, and SUMMARY.md across folders.

Everything is computed from the folders' files (runs/, eval/, verify/, steps/), never
from wandb. One module per part: data (reading), statistics (intervals), claims
(verdict rules), tables, figures, markdown (REPORT.md) and summary (SUMMARY.md).
"""

from .markdown import write_report
from .summary import write_summary

__all__ = ["write_report", "write_summary"]

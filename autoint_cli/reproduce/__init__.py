"""Reproduce the paper's tables: plan the runs (`plan`), run them here or on SLURM (`launch`)."""

from .launch import SlurmOptions, collect_commands, run_local, write_slurm
from .plan import PARTS, PlannedRun, plan, summary

__all__ = [
    "PARTS",
    "PlannedRun",
    "SlurmOptions",
    "collect_commands",
    "plan",
    "run_local",
    "summary",
    "write_slurm",
]

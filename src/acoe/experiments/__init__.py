"""Benchmark grids: specs (`spec`), units of work (`cells`) and their runners (`runner`)."""

from .runner import run_grid
from .spec import GridSpec, load_spec, preset_names, preset_summaries

__all__ = ["GridSpec", "load_spec", "preset_names", "preset_summaries", "run_grid"]

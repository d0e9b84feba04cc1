"""Robustness campaigns: many bench runs over maneuvers x controllers x tire samplings x speeds x
friction levels, run on a process pool or a Dask cluster, stored run by run, and reported.

- :mod:`.spec`: the campaign TOML and the enumeration of runs (run index -> everything a run needs);
- :mod:`.runner`: execution (``concurrent.futures`` process pool or Dask futures), resume;
- :mod:`.store`: the per-run records on disk (append-only JSON lines + one folder per run);
- :mod:`.report`: tables, worst runs with their replay commands, figures, Markdown;
- :mod:`.cli`: ``gcmpc-bench campaign``.
"""

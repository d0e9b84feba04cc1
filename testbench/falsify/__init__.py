"""Falsification: search the tire trajectory, friction, initial state and maneuver for the run
that breaks the envelope (lowest robustness, :mod:`testbench.robustness`), with CMA-ES, against
the same budget of uniform random runs.

- :mod:`.space`: the search space (named dimensions in a unit cube, parameterized tires);
- :mod:`.spec`: the falsification TOML, and a point of the space -> a campaign run;
- :mod:`.search`: batched evaluation on the campaign engine's pool or Dask, resumable store;
- :mod:`.report`: worst runs (replay commands, Figure 3), progress against evaluations;
- :mod:`.cli`: ``gcmpc-bench falsify``.
"""

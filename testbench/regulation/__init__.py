"""Regulatory maneuvers judged as the regulations judge them (issue 17).

- :mod:`testbench.regulation.criteria`: the pass/fail criteria and metrics on recorded time
  series (FMVSS 126 / UN R140 sine with dwell, the slowly increasing steer's A, ISO 7401 step).
- :mod:`testbench.regulation.iso3888`: the ISO 3888-2 course, its cone check and the
  path-following robot driver (driver kind ``iso3888_2``).
- :mod:`testbench.regulation.procedures`: the procedures on a plant FMU (A on the plant under
  test, the FMVSS 126 amplitude series, ISO 7401, the ISO 3888-2 entry-speed search).
- :mod:`testbench.regulation.report`: tables and figures; :mod:`testbench.regulation.cli`: the
  ``gcmpc-bench regulation`` subcommand.

Nothing is imported here, so that the driver registry can import the ISO 3888-2 driver alone.
"""

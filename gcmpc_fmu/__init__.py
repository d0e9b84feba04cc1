"""gcmpc-fmu: a Guaranteed Cost MPC steer-by-wire driver assistance, its plant as FMUs, its bench.

The package's face (import what you use; nothing is imported here):

- :mod:`gcmpc_fmu.controller`: the controller interface (``VehicleMeasurement``,
  ``SteeringCommand``, ``SteeringController``, ``PassThrough``);
- :mod:`gcmpc_fmu.controllers`: the registry, ``make_controller(name, vehicle=, box=, Ts=,
  **settings)``, ``register_controller``, ``available_controllers``;
- :mod:`gcmpc_fmu.das`: the GCMPC driver assistance ("gcmpc", "nominal") and ``DasSettings``;
- :mod:`gcmpc_fmu.status`: the solver-status vocabulary, read from ``can_dbc/sbw.dbc``;
- :mod:`gcmpc_fmu.gcmpc`: the generic guaranteed-cost MPC library (``GCMPC``,
  ``GCMPCSettings``, the backend registry);
- :mod:`gcmpc_fmu.schedule`: the gain schedule of designs and its disk cache;
- :mod:`gcmpc_fmu.can`: the SocketCAN steer-by-wire nodes.
"""

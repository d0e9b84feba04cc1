"""Generic guaranteed-cost robust MPC (GCMPC) for norm-bounded uncertain linear systems.

    from gcmpc_fmu.gcmpc import UncertainSystem, GCMPC, GCMPCSettings
    system = UncertainSystem(F, G, H, Ex, Eu)
    mpc = GCMPC(system, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o,
                settings=GCMPCSettings(soft=True, backend="daqp", backup="clarabel"))
    sol = mpc.solve(x0)          # sol.u, sol.status, sol.cost_bound, sol.slack, sol.reason, ...

Backends by name: :func:`available_backends` ("daqp", "osqp": the sound QP; "clarabel": the
exact SOCP). Equations, guarantees and deviations from the paper: ``docs/gcmpc.md``.
"""

from .backends import available_backends, backend_names, register_backend
from .condensed import ExtraRows
from .design import Design, make_design
from .mpc import GCMPC, REASONS, Solution
from .settings import GCMPCSettings
from .system import GCMPCError, UncertainSystem

__all__ = ["GCMPC", "REASONS", "Design", "ExtraRows", "GCMPCError", "GCMPCSettings", "Solution",
           "UncertainSystem", "available_backends", "backend_names", "make_design",
           "register_backend"]

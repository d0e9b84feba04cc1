"""Generic guaranteed-cost robust MPC (GCMPC) for norm-bounded uncertain linear systems.

    from gcmpc_fmu.gcmpc import UncertainSystem, GCMPC
    system = UncertainSystem(F, G, H, Ex, Eu)
    mpc = GCMPC(system, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, soft=False, S=None, design="riccati")
    sol = mpc.solve(x0)          # sol.u, sol.status, sol.cost_bound, sol.slack, ...

Equations, guarantees and deviations from the paper: ``docs/gcmpc.md``.
"""

from .design import Design, make_design
from .mpc import GCMPC, Solution
from .system import GCMPCError, UncertainSystem

__all__ = ["GCMPC", "Design", "GCMPCError", "Solution", "UncertainSystem", "make_design"]

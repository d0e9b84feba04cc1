"""Uncertain affine-force-input (AFI) bicycle model and the augmented 6-state discrete system.

Frames and signs: ISO 8855 body axes, SI units; slip and force signs of :mod:`gcmpc_fmu.tire`.

Linear bicycle (driver-intent reference, paper Sec. III-A), x_l = [vy, r], u_l = delta [rad]:

    A_l = [[-(Cf+Cr)/(m vx), -(a Cf - b Cr)/(m vx) - vx],
           [-(a Cf - b Cr)/(Iz vx), -(a^2 Cf + b^2 Cr)/(Iz vx)]],   B_l = [Cf/m, a Cf/Iz]

AFI model (Sec. III-B), derived from the nonlinear single-track with cos(delta) = 1:
m dvy/dt = Fyf + Fyr - m vx r,  Iz dr/dt = a Fyf - b Fyr. The rear force is linearized in the
slip variable z = (vy - b r)/vx about z_hat:

    Fyr ~= Fyr(alpha_hat) - Cz (z - z_hat)

``rear_slip="tan"`` (default): z = tan(alpha_r) exactly, z_hat = tan(alpha_hat),
Cz = C_hat(alpha_hat) cos^2(alpha_hat) (chain rule of alpha = atan z), so the model is the exact
first-order expansion of the nonlinear rear axle. ``rear_slip="angle"``: the paper's small-angle
form, z ~ alpha_r, z_hat = alpha_hat, Cz = C_hat. Either way, with the intermediary values of
:mod:`gcmpc_fmu.uncertain_tire` (C_bar, F_bar):

    A_afi = [[-Cz/(m vx), b Cz/(m vx) - vx], [+b Cz/(Iz vx), -b^2 Cz/(Iz vx)]]
    B_afi = [1/m, a/Iz],   c_afi = (Fyr_bar + Cz z_hat) [1/m, -b/Iz]

(the paper prints -b C/(Iz vx) in entry (2,1): the rear force's yaw moment gives +).

Uncertainty: three scalar channels, diagonal Delta = diag(g_c, g_f, g_b), |g| <= 1:
the rear stiffness error g_c dCz (z_hat - z), the rear force error g_f dF_r(alpha_hat), both
along h_r = [1/m, -b/Iz], and the front force error g_b e_b u along h_f = [1/m, a/Iz], where
e_b = sup dF_f/|F_bar_f| over the monotone branch (so every front force reachable through
F_bar_f^{-1} is covered). With x = [vy_ref, r_ref, delta_ref, vy, r, 1] and u = Fyf / s_F
(``force_scale`` s_F, default 1000: u in kN):

    A  = [[A_l, B_l, 0_{2x3}], [0_{1x6}], [0_{2x3}, A_afi, c_afi], [0_{1x6}]]
    B  = s_F [0, 0, 0, 1/m, a/Iz, 0]^T
    Hc = s_F [[0_{3x3}], [1/m, 1/m, 1/m], [-b/Iz, -b/Iz, a/Iz], [0_{1x3}]]
    Ex = [dCz [0,0,0,-1/vx, b/vx, z_hat]; dF_r e_6^T; 0] / s_F,    Eu = [0, 0, e_b]^T

so that dx/dt = (A + Hc D Ex) x + (B + Hc D Eu) u.

Speed cell (``vx_cell`` = (v_lo, v_hi) around the design speed v_g, optional): the plant runs at
the measured vx, the model at v_g. A_afi is affine in 1/vx (the rear force's slip z = (vy - b r)
/ vx) and in vx (the -vx r term), so for every vx in the cell the difference is covered by two
more channels (|delta| <= 1, so q = 5):

    rear slip at 1/vx:  Cz_true (vy - b r)(1/vx - 1/v_g), along h_r,
                        Ex row (C_bar + dC) rho_1 [0,0,0,-1,b,0] / s_F,  rho_1 = max |1/vx - 1/v_g|
    -vx r:              (v_g - vx) r, along e_vy (unit m/s^2),  Ex row rho_2 e_r,
                        rho_2 = max |vx - v_g|

(the rear channels' own 1/vx is that of v_g: the stiffness error at the true speed differs from
it by dCz (vy - b r)(1/vx - 1/v_g), inside the first term because |Cz_true| <= C_bar + dC). With
them, the one-step prediction set at v_g contains the plant's step at any speed of the cell (to
the same first order in Ts as the other channels: D held over the step).

Discretization with D and u held over a step (zero-order hold; the paper calls it first order):
exp(Ts [[A, B, Hc], [0, 0, 0]]) = [[F, G, H], [0, I, 0]]; Ex and Eu are unchanged.

Additive channel (``additive`` = (b_vy [m/s], b_r [rad/s]) per step, the box's ``add_vy`` /
``add_r``): the discrete next state may differ from the set above by a on the rows vy, r with
|a_vy| <= b_vy, |a_r| <= b_r. The library's channel is W d with ||d||_2 <= 1; with p the number
of nonzero bounds, W = sqrt(p) W_box, W_box the columns b_j e_j (:func:`additive_matrices`):
the ellipse {W d} contains the box {W_box t : |t_j| <= 1} (sum_j (t_j / sqrt(p))^2 <= 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from gcmpc_fmu.uncertain_tire import TireEnvelope
from gcmpc_fmu.vehicle import VehicleParams

N_STATES = 6
STATE_NAMES = ("vy_ref", "r_ref", "delta_ref", "vy", "r", "one")
DEFAULT_TS = 0.02  # s
DEFAULT_FORCE_SCALE = 1000.0  # N per input unit (kN)


def _check_vx(vx: float) -> None:
    if not (math.isfinite(vx) and vx > 0.0):
        raise ValueError(f"longitudinal speed vx must be finite and > 0 m/s, got {vx!r}")


def linear_bicycle(p: VehicleParams, vx: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(A_l, B_l) of the linear bicycle, x = [vy, r], u = delta [rad], nominal Cf, Cr."""
    _check_vx(vx)
    m, Iz, a, b, Cf, Cr = p.m, p.Iz, p.a, p.b, p.Cf, p.Cr
    A = np.array([[-(Cf + Cr) / (m * vx), -(a * Cf - b * Cr) / (m * vx) - vx],
                  [-(a * Cf - b * Cr) / (Iz * vx), -(a * a * Cf + b * b * Cr) / (Iz * vx)]])
    B = np.array([[Cf / m], [a * Cf / Iz]])
    return A, B


@dataclass(frozen=True)
class RearLinearization:
    """Rear-axle linearization at alpha_hat [rad]: slip variable z_hat, stiffness in z [N]."""

    alpha_hat: float
    z_hat: float  # tan(alpha_hat) or alpha_hat
    Cz_bar: float  # N per unit z
    dCz: float  # noqa: N815
    Fr_bar: float  # N
    dFr: float  # N  # noqa: N815


def slip_window(rear: TireEnvelope, alpha_hat: float, d: float) -> tuple[float, float]:
    """The rear-slip interval [rad] of the sound extension: [alpha_hat - d, alpha_hat + d]
    intersected with the robust monotone range |alpha| <= robust peak (which the rear-slip
    envelope rows keep the predicted slip in anyway)."""
    if not (math.isfinite(d) and 0.0 < d < math.pi / 4):
        raise ValueError(f"slip window half-width must be in (0, 45 deg), got {d!r}")
    pk = rear.alpha_peak_robust
    lo, hi = max(alpha_hat - d, -pk), min(alpha_hat + d, pk)
    if not lo < alpha_hat < hi:
        raise ValueError(f"alpha_hat={alpha_hat:.4f} rad must lie inside the robust slip range "
                         f"+-{pk:.4f} rad for a slip window")
    return lo, hi


def rear_linearization(rear: TireEnvelope, alpha_hat: float, rear_slip: str = "tan",
                       window: tuple[float, float] | None = None) -> RearLinearization:
    """Intermediary rear stiffness / force and their deviations at ``alpha_hat`` [rad].

    ``window`` (a_lo, a_hi) [rad] (the notes' sound extension, see :func:`slip_window`): the
    stiffness bounds are taken over [a_lo, a_hi] x W instead of at alpha_hat only. By the
    mean value theorem,
    Fyr(z) = Fyr(z_hat) - Cz_eff (z - z_hat) with Cz_eff between the min and max of
    Cz = C_hat cos^2 (or C_hat) over that interval and W, so the uncertain AFI model covers the
    true rear axle for every slip in the window (the controller constrains the slip to it).
    """
    if rear_slip not in ("tan", "angle"):
        raise ValueError(f"rear_slip must be 'tan' or 'angle', got {rear_slip!r}")
    if not (math.isfinite(alpha_hat) and abs(alpha_hat) < math.pi / 4):
        raise ValueError(f"alpha_hat must be a finite slip below 45 deg, got {alpha_hat!r}")
    z = math.tan(alpha_hat) if rear_slip == "tan" else alpha_hat
    if window is None:
        k = math.cos(alpha_hat) ** 2 if rear_slip == "tan" else 1.0
        C_bar, dC = float(rear.C_bar(alpha_hat)) * k, float(rear.dC(alpha_hat)) * k
    else:
        lo_a, hi_a = window
        if not lo_a <= alpha_hat <= hi_a:
            raise ValueError(f"slip window {window!r} must contain alpha_hat={alpha_hat!r}")
        a = np.concatenate([[lo_a, hi_a], rear.alpha[(rear.alpha >= lo_a) & (rear.alpha <= hi_a)]])
        k = np.cos(a) ** 2 if rear_slip == "tan" else np.ones_like(a)
        hi = float(np.max(np.interp(a, rear.alpha, rear.C_sup) * k))
        lo = float(np.min(np.interp(a, rear.alpha, rear.C_inf) * k))
        C_bar, dC = 0.5 * (hi + lo), 0.5 * (hi - lo)
    return RearLinearization(alpha_hat, z, C_bar, dC, float(rear.F_bar(alpha_hat)),
                             float(rear.dF(alpha_hat)))


@dataclass(frozen=True)
class AugmentedSystem:
    """The augmented uncertain system at one operating point (vx, alpha_hat_r).

    Continuous: A (6x6), B (6x1), Hc (6xq), Ex (qx6), Eu (qx1), q = 3 (5 with a speed cell).
    Discrete (ZOH, Ts): F, G, H.
    State x = [vy_ref, r_ref, delta_ref, vy, r, 1] (m/s, rad/s, rad, m/s, rad/s, -),
    input u = Fyf / force_scale. ``e_b`` is the front multiplicative bound used in Eu.
    """

    vx: float
    alpha_hat_r: float
    Ts: float
    force_scale: float
    rear_slip: str
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    Hc: NDArray[np.float64]
    Ex: NDArray[np.float64]
    Eu: NDArray[np.float64]
    F: NDArray[np.float64]
    G: NDArray[np.float64]
    H: NDArray[np.float64]
    e_b: float
    rear: RearLinearization
    W: NDArray[np.float64] | None = None  # (6, p) additive channel, ||d|| <= 1 (None: none)
    W_box: NDArray[np.float64] | None = None  # (6, p) its box, |t_j| <= 1 (None: none)


def additive_matrices(additive: tuple[float, float]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """(W, W_box) of the additive channel for the per-step bounds (b_vy [m/s], b_r [rad/s]) on
    the rows vy, r of the augmented state (module docstring), None when both are 0.

    W_box has one column b_j e_j per nonzero bound (the box |t_j| <= 1 is the bounds' box);
    W = sqrt(p) W_box, whose ball ||d||_2 <= 1 contains that box."""
    b_vy, b_r = (float(v) for v in additive)
    for name, v in (("b_vy", b_vy), ("b_r", b_r)):
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"additive bound {name} must be finite and >= 0, got {v!r}")
    cols = [(3, b_vy), (4, b_r)]
    cols = [(i, v) for i, v in cols if v > 0.0]
    if not cols:
        return None
    W_box = np.zeros((N_STATES, len(cols)))
    for j, (i, v) in enumerate(cols):
        W_box[i, j] = v
    return math.sqrt(len(cols)) * W_box, W_box


def afi_matrices(p: VehicleParams, vx: float, lin: RearLinearization
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(A_afi 2x2, B_afi 2x1 per N, c_afi 2) of the intermediary AFI model at ``lin``."""
    _check_vx(vx)
    m, Iz, b = p.m, p.Iz, p.b
    Cz = lin.Cz_bar
    A = np.array([[-Cz / (m * vx), b * Cz / (m * vx) - vx],
                  [b * Cz / (Iz * vx), -b * b * Cz / (Iz * vx)]])
    B = np.array([[1.0 / m], [p.a / Iz]])
    f0 = lin.Fr_bar + Cz * lin.z_hat
    c = np.array([f0 / m, -b * f0 / Iz])
    return A, B, c


def discretize_zoh(A: NDArray[np.float64], B: NDArray[np.float64], H: NDArray[np.float64],
                   Ts: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(F, G, Hd) from exp(Ts [[A, B, H], [0, 0, 0]]): inputs and uncertainty held over Ts [s]."""
    if not (math.isfinite(Ts) and Ts > 0.0):
        raise ValueError(f"sampling time Ts must be > 0 s, got {Ts!r}")
    n, nb, nh = A.shape[0], B.shape[1], H.shape[1]
    M = np.zeros((n + nb + nh, n + nb + nh))
    M[:n, :n], M[:n, n:n + nb], M[:n, n + nb:] = A, B, H
    E = expm(Ts * M)
    return E[:n, :n], E[:n, n:n + nb], E[:n, n + nb:]


def augmented_system(p: VehicleParams, front: TireEnvelope, rear: TireEnvelope, vx: float,
                     alpha_hat_r: float, Ts: float = DEFAULT_TS,
                     force_scale: float = DEFAULT_FORCE_SCALE, rear_slip: str = "tan",
                     uncertain: bool = True,
                     window: tuple[float, float] | None = None,
                     vx_cell: tuple[float, float] | None = None,
                     additive: tuple[float, float] = (0.0, 0.0)) -> AugmentedSystem:
    """Build the augmented system of the module docstring at (vx [m/s], alpha_hat_r [rad]).

    ``uncertain=False`` zeroes Ex and Eu (the nominal design: intermediary model, no Delta).
    ``window`` (a_lo, a_hi) [rad]: rear stiffness bounds over that slip interval x W.
    ``vx_cell`` (v_lo, v_hi) [m/s] containing vx: two more channels covering every speed of the
    cell (module docstring; ignored when ``uncertain=False``).
    ``additive`` (b_vy [m/s], b_r [rad/s]): the per-step additive bounds (module docstring;
    ignored when ``uncertain=False``).
    """
    _check_vx(vx)
    if vx_cell is not None and not (0.0 < vx_cell[0] <= vx <= vx_cell[1]
                                    and math.isfinite(vx_cell[1])):
        raise ValueError(f"vx_cell {vx_cell!r} must be a finite positive interval containing "
                         f"vx={vx!r}")
    if not (math.isfinite(force_scale) and force_scale > 0.0):
        raise ValueError(f"force_scale must be > 0 N, got {force_scale!r}")
    lin = rear_linearization(rear, alpha_hat_r, rear_slip, window)
    A_l, B_l = linear_bicycle(p, vx)
    A_afi, B_afi, c_afi = afi_matrices(p, vx, lin)
    A = np.zeros((6, 6))
    A[0:2, 0:2], A[0:2, 2:3] = A_l, B_l
    A[3:5, 3:5], A[3:5, 5] = A_afi, c_afi
    B = np.zeros((6, 1))
    B[3:5] = B_afi * force_scale
    hr = np.array([1.0 / p.m, -p.b / p.Iz])
    hf = np.array([1.0 / p.m, p.a / p.Iz])
    q = 3 if vx_cell is None or not uncertain else 5
    Hc = np.zeros((6, q))
    Hc[3:5, 0], Hc[3:5, 1], Hc[3:5, 2] = hr, hr, hf
    Hc[:, :3] *= force_scale
    Ex = np.zeros((q, 6))
    Eu = np.zeros((q, 1))
    e_b = front.e_b if uncertain else 0.0
    if uncertain:
        Ex[0, 3:6] = lin.dCz * np.array([-1.0 / vx, p.b / vx, lin.z_hat]) / force_scale
        Ex[1, 5] = lin.dFr / force_scale
        Eu[2, 0] = e_b
    if q == 5:
        assert vx_cell is not None
        lo, hi = vx_cell
        rho1 = max(abs(1.0 / lo - 1.0 / vx), abs(1.0 / hi - 1.0 / vx))
        rho2 = max(vx - lo, hi - vx)
        Hc[3:5, 3] = hr * force_scale
        Ex[3, 3:5] = (lin.Cz_bar + lin.dCz) * rho1 * np.array([-1.0, p.b]) / force_scale
        Hc[3, 4] = 1.0
        Ex[4, 4] = rho2
    F, G, H = discretize_zoh(A, B, Hc, Ts)
    add = additive_matrices(additive) if uncertain else None
    W, W_box = (None, None) if add is None else add
    return AugmentedSystem(vx=float(vx), alpha_hat_r=float(alpha_hat_r), Ts=float(Ts),
                           force_scale=float(force_scale), rear_slip=rear_slip, A=A, B=B, Hc=Hc,
                           Ex=Ex, Eu=Eu, F=F, G=G, H=H, e_b=float(e_b), rear=lin, W=W,
                           W_box=W_box)


def reference_step(p: VehicleParams, vx: float, Ts: float = DEFAULT_TS
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Discrete (ZOH) linear bicycle (Fd 2x2, Gd 2x1): [vy_ref, r_ref]+ = Fd x + Gd delta."""
    A_l, B_l = linear_bicycle(p, vx)
    F, G, _ = discretize_zoh(A_l, B_l, np.zeros((2, 0)), Ts)
    return F, G

"""The toy plant of the peer scripts (peer.py, villas_peer.py): the paper's four DGs at their
operating point, each DG's setpoints (omega_n, v_n) integrating the rates the controller sends.
"""
import math

m_p = [9.4e-5, 9.4e-5, 18.8e-5, 18.8e-5]
n_q = [1.3e-3, 1.3e-3, 2.6e-3, 2.6e-3]
p = [21396.0, 21396.0, 10698.0, 10698.0]
q = [9722.0, 7205.0, 16506.0, 12691.0]
w_n = [2 * math.pi * 60.0] * 4
v_n = [352.0, 352.0, 376.0, 376.0]
h = 1e-3


def measurements(nan_v_od_of=None):
    """Every DG's omega, v_od, p, q, omega_n, v_n in the default map's order; DG
    `nan_v_od_of` (0-based) with a NaN v_od."""
    vals = []
    for i in range(4):
        v_od = float("nan") if i == nan_v_od_of else v_n[i] - n_q[i] * q[i]
        vals += [w_n[i] - m_p[i] * p[i], v_od, p[i], q[i], w_n[i], v_n[i]]
    return vals


def integrate(rates):
    """One period of the rates (u_f, u_v per DG, as a controller frame carries them from its
    slot 2 on) into the setpoints."""
    for i in range(4):
        w_n[i] += h * rates[2 * i]
        v_n[i] += h * rates[2 * i + 1]

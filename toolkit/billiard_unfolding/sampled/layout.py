"""Named layouts of the vectors the sampled-data Functions exchange, and the codes stored in them.

Every index into the controller's state ``x``, its parameters ``p`` and its diagnostics
``diag`` goes through :data:`STATE`, :data:`PARAMS` and :data:`DIAG`, never a bare number,
so that the Python side, the FMUs and the compiled loop of the studies agree on one layout:
the C code includes the same indices, as C defines in ``sampled_layout.h`` generated
from these dictionaries (:func:`billiard_unfolding.fmu.equations.layout_header`).

The three controllers share one state layout, so that an FMU or a C loop can hold any of
them in the same array; the entries a controller does not use stay 0.
"""

from __future__ import annotations

__all__ = ["COMPENSATION_CODES", "CONTROLLERS", "DIAG", "ESTIMATORS", "ND", "NP", "NX", "OBSERVERS", "PARAMS", "STATE"]

#: The sampled controllers by name -> name of their CasADi Function.
CONTROLLERS = {"unfolding": "controller_step", "naive": "naive_controller_step", "mirror": "mirror_controller_step"}
#: Compensations of the restitution losses, by the code of ``p[compensation]``.
COMPENSATION_CODES = ("none", "known", "learned")
#: Observer discretisations, by the code of ``p[observer]``.
OBSERVERS = ("discrete", "hold")
#: Copy-index estimators for noisy samples, by the code of ``p[estimator]``
#: (:func:`~billiard_unfolding.sampled.copy_estimate_function`; both are the exact rule without noise).
ESTIMATORS = ("filter", "two-sample")


def _layout(*names: str) -> dict[str, int]:
    return {n: i for i, n in enumerate(names)}


#: Controller state ``x`` (the same layout for the three controllers; unused entries stay 0).
STATE = _layout(
    "copy1", "copy2",  # copy index per axis (the estimator's state)
    "qinf1", "qinf2",  # last rebuilt unfolded position (naive: the last sample in P)
    "qhat1", "qhat2", "vhat1", "vhat2",  # observer, predicted for this sample
    "t_prev", "started",  # time of the last sample; 0 before the first one
    "mode1", "mode2", "wall1", "wall2", "refcopy1", "refcopy2", "switches",  # mirror automaton
    "qinfpp1", "qinfpp2", "t_pp",  # the sample before the last one (unfolded)
    "acc1", "acc2", "accpp1", "accpp2",  # unfolded acceleration applied after the last / the one before
    "samples",  # samples seen (0, 1, 2: the estimator's velocity needs two)
    # the estimator's own filter (used when noise_std > 0): unfolded position and velocity
    # after the last sample, and their covariance (see copy_estimate_function)
    "kq1", "kq2", "kv1", "kv2", "kp11_1", "kp11_2", "kp12_1", "kp12_2", "kp22_1", "kp22_2",
    "kr1", "kr2",  # its estimate of the noise variance from the residuals (0 before the first sample)
    "ffwd1", "ffwd2",  # the compensation's feed-forward m (unfolded acceleration) at the last sample
    # compensation 2 (e learned): the regressor filters, predicted for this sample like the
    # observer, and the least-squares sums S, C of the estimate e_hat = C / S
    "psi1", "psi2", "dpsi1", "dpsi2", "chi1", "chi2", "dchi1", "dchi2", "ls_S", "ls_C",
)
#: Controller parameters ``p``.
PARAMS = _layout(
    "L1", "L2", "l11", "l12", "l21", "l22", "k11", "k12", "k21", "k22",
    "y0_1", "y0_2", "vy1", "vy2",  # free-ball reference y_inf(t) = y0 + vy t
    "u_max",  # saturation |u_j| <= u_max (inf: none)
    "observer",  # 0 discrete (pole-matched), 1 hold
    "external",  # 1: the reference comes from the input ``ref``
    "noise_std",  # standard deviation of the position noise the estimator assumes
    "estimator",  # copy-index estimator with noise: 0 its filter, 1 the rule before it (ESTIMATORS)
    "restitution",  # the coefficient of restitution e the estimator's filter assumes at the edges (0, 1]
    "compensation",  # of the restitution losses: 0 none (controller (4)), 1 known (e = restitution),
                     # 2 learned (restitution is the initial guess of e)
)
#: Diagnostics ``diag``.
DIAG = _layout("qinf1", "qinf2", "copy1", "copy2", "yinf1", "yinf2", "err1", "err2", "sigma1", "sigma2",
               "u_raw1", "u_raw2", "e_hat", "overflow")
NX, NP, ND = len(STATE), len(PARAMS), len(DIAG)

#: The entries of the estimator's filter in :data:`STATE`, for axis 1 (axis 2 is the next index).
_FILTER_STATE = ("kq1", "kv1", "kp11_1", "kp12_1", "kp22_1", "kr1")


def _gains(p, j):
    """The gains ``(l1, l2, k1, k2)`` of axis ``j`` in the parameter vector ``p``."""
    g = [p[PARAMS["l11"] + i] for i in range(8)]
    return g[2 * j], g[2 * j + 1], g[4 + 2 * j], g[4 + 2 * j + 1]

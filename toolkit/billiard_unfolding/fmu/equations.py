"""The CasADi Functions whose generated C code the FMUs evaluate.

* UnfoldingController, Co-Simulation: ``controller_step``
  (:func:`billiard_unfolding.sampled.controller_step_function`), the sampled controller
  the studies run, evaluated at every communication point.
* UnfoldingController, Model Exchange: ``controller_me``, the continuous controller (4)
  (:func:`billiard_unfolding.controller.controller_function`) with ``q_inf`` rebuilt from
  the sample by the same copy-index estimator
  (:func:`billiard_unfolding.sampled.copy_estimate_function`) and the force saturated at
  ``u_max``; ``controller_me_fwd`` its forward derivative with respect to ``q``, ``qhat``
  and ``vhat`` (the FMU's directional derivatives).
* RectangularBilliard, Co-Simulation: ``billiard_zoh_segment``
  (:func:`billiard_unfolding.sampled.zoh_segment_function`), looped by
  ``fmu/RectangularBilliard/zoh.c``.
* ``billiard_plant`` is plant (1) as seen by Model Exchange: state ``x = (q, dq)``, input
  ``u``, lengths ``L`` and the resting-contact flags ``k`` (-1 / +1 on the edge
  ``q_j = 0`` / ``q_j = L_j``, 0 free); outputs the state derivative and the four event
  indicators ``(z_L, z_R, z_B, z_T)``.  ``billiard_plant_fwd`` is its forward derivative
  with respect to ``x`` and ``u``.  ``billiard_impact`` is an impact in Model Exchange: the
  rebound, and whether it becomes resting contact (:func:`billiard_unfolding.impact.impact_function`,
  the law the hybrid model's transition calls too).

Examples
--------
>>> f = plant_function()
>>> [float(v) for v in f(x=[1, 0.5, 2, 0], u=[0, -1], L=[3, 1], k=[0, 0])["dx"].full().ravel()]
[2.0, 0.0, 0.0, -1.0]
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from .. import sampled as S
from ..controller import controller_function
from ..impact import impact_function
from ..tables import MAX_COPY

__all__ = [
    "controller_me_function",
    "controller_me_fwd_function",
    "dependencies",
    "impact_function",
    "layout_header",
    "plant_function",
    "plant_fwd_function",
]


@lru_cache(maxsize=1)
def controller_me_function() -> ca.Function:
    """``controller_me(q, x, t, p, ref, qhat, vhat) -> (u, dqhat, dvhat, x_commit, diag)``.

    ``x`` and ``p`` have the layouts of :data:`billiard_unfolding.sampled.STATE` and
    :data:`~billiard_unfolding.sampled.PARAMS` (only the estimator's entries of ``x`` are
    used: copy, last ``q_inf``, ``t_prev``, ``started``); ``x_commit`` is ``x`` with this
    sample's estimate, stored when the integrator completes a step.  Its force is continuous
    in the observer's state, so it does not coast through crossings (the ``coast`` output of
    :func:`~billiard_unfolding.sampled.copy_estimate_function`, which holds a sampled force at 0
    for a period, is left unused here).
    """
    q = ca.SX.sym("q", 2)
    x = ca.SX.sym("x", S.NX)
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", S.NP)
    ref = ca.SX.sym("ref", 6)
    qh = ca.SX.sym("qhat", 2)
    vh = ca.SX.sym("vhat", 2)
    P, X = S.PARAMS, S.STATE
    ctrl = controller_function()
    xc = ca.SX(x)
    qinf, sig, copy, y, dy, ddy = ([None, None] for _ in range(6))
    for j in (0, 1):
        copy[j], qinf[j], _ = S._estimate(q[j], x, t, p, j, vh[j], xc)  # ME: a continuous force, no coasting
        sig[j] = 1 - 2 * (copy[j] - 2 * ca.floor(copy[j] / 2))
        ext = p[P["external"]] > 0
        y[j] = ca.if_else(ext, ref[j], p[P["y0_1"] + j] + p[P["vy1"] + j] * t)
        dy[j] = ca.if_else(ext, ref[2 + j], p[P["vy1"] + j])
        ddy[j] = ca.if_else(ext, ref[4 + j], 0)
        xc[X["copy1"] + j] = copy[j]
    qinf_v, sig_v = ca.vertcat(*qinf), ca.vertcat(*sig)
    u, dqh, dvh = ctrl(qinf_v, sig_v, ca.vertcat(*y), ca.vertcat(*dy), ca.vertcat(*ddy), qh, vh,
                       p[P["l11"]:P["l11"] + 8])
    umax = p[P["u_max"]]
    us = ca.fmin(ca.fmax(u, -umax), umax)
    for j in (0, 1):  # the acceleration at the commit stands for the force until the next one
        S._advance_estimator(x, xc, t, j, qinf[j], sig_v[j] * us[j])
    S._advance_time(x, xc, t)
    dvh = dvh + sig_v * (us - u)  # the observer is told the force applied
    err = qinf_v - ca.vertcat(*y)
    diag = ca.vertcat(qinf_v, *copy, *y, err, sig_v, u, p[P["restitution"]], 0)
    return ca.Function("controller_me", [q, x, t, p, ref, qh, vh], [us, dqh, dvh, xc, diag],
                       ["q", "x", "t", "p", "ref", "qhat", "vhat"], ["u", "dqhat", "dvhat", "x_commit", "diag"])


@lru_cache(maxsize=1)
def controller_me_fwd_function() -> ca.Function:
    """``controller_me_fwd``: the inputs of ``controller_me`` plus seeds for q, qhat, vhat."""
    f = controller_me_function()
    ins = f.sx_in()
    outs = f.call(ins)[:3]
    seeds = [ca.SX.sym(f"d_{n}", 2) for n in ("q", "qhat", "vhat")]
    v = ca.vertcat(ins[0], ins[5], ins[6])
    dv = ca.vertcat(*seeds)
    return ca.Function("controller_me_fwd", [*ins, *seeds], [ca.jtimes(o, v, dv) for o in outs],
                       [*f.name_in(), "d_q", "d_qhat", "d_vhat"], ["d_u", "d_dqhat", "d_dvhat"])


def layout_header() -> str:
    """``sampled_layout.h``: the indices of the state, parameter and diagnostic vectors."""
    lines = ["/* generated from billiard_unfolding.sampled by billiard_unfolding.fmu.build: do not edit */",
             "#ifndef SAMPLED_LAYOUT_H", "#define SAMPLED_LAYOUT_H",
             f"#define SAMPLED_NX {S.NX}", f"#define SAMPLED_NP {S.NP}", f"#define SAMPLED_ND {S.ND}",
             f"#define ZOH_MAX_SEGMENTS {S.MAX_SEGMENTS}L", *S.zoh_work_defines("#define ", " "),
             *S.controller_work_defines("#define ", " "),
             f"#define ESTIMATOR_COAST_TRUST {float(S.ESTIMATOR['coast_trust'])!r}",
             f"#define COPY_MAX {float(MAX_COPY)!r} /* billiard_unfolding.tables.MAX_COPY */"]
    for prefix, table in (("X_", S.STATE), ("P_", S.PARAMS), ("D_", S.DIAG)):
        lines += [f"#define {prefix}{name} {i}" for name, i in table.items()]
    return "\n".join([*lines, "#endif", ""])


@lru_cache(maxsize=1)
def plant_function() -> ca.Function:
    """``billiard_plant(x, u, L, k) -> (dx, z)`` (see the module docstring)."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    L = ca.SX.sym("L", 2)
    k = ca.SX.sym("k", 2)
    q, dq = x[:2], x[2:]
    ddq = ca.vertcat(*[ca.if_else(k[j] == 0, u[j], 0) for j in (0, 1)])
    z = []
    for j in (0, 1):
        z.append(ca.if_else(k[j] == -1, -u[j], q[j]))  # edge q_j = 0 (L or B)
        z.append(ca.if_else(k[j] == 1, u[j], L[j] - q[j]))  # edge q_j = L_j (R or T)
    return ca.Function(
        "billiard_plant",
        [x, u, L, k],
        [ca.vertcat(dq, ddq), ca.vertcat(*z)],
        ["x", "u", "L", "k"],
        ["dx", "z"],
    )


@lru_cache(maxsize=1)
def plant_fwd_function() -> ca.Function:
    """``billiard_plant_fwd``: the plant's inputs plus seeds for ``x`` and ``u``."""
    f = plant_function()
    ins = f.sx_in()
    outs = f.call(ins)
    dx, du = ca.SX.sym("d_x", 4), ca.SX.sym("d_u", 2)
    v = ca.vertcat(ins[0], ins[1])
    dv = ca.vertcat(dx, du)
    return ca.Function(
        "billiard_plant_fwd",
        [*ins, dx, du],
        [ca.jtimes(o, v, dv) for o in outs],
        [*f.name_in(), "d_x", "d_u"],
        ["d_dx", "d_z"],
    )


#: model name -> (Function, its inputs as FMU variables, its outputs as FMU variables) behind the
#: model's derivatives and event indicators in Model Exchange
_STRUCTURE = {
    "RectangularBilliard": (
        plant_function,
        {"x": ("q1", "q2", "dq1", "dq2"), "u": ("u1", "u2")},
        {"dx": ("der(q1)", "der(q2)", "der(dq1)", "der(dq2)"), "z": ("z_L", "z_R", "z_B", "z_T")},
    ),
    "UnfoldingController": (
        controller_me_function,
        {"q": ("q1", "q2"), "ref": ("yext1", "yext2", "dyext1", "dyext2", "ddyext1", "ddyext2"),
         "qhat": ("qhat1", "qhat2"), "vhat": ("vhat1", "vhat2")},
        {"dqhat": ("der(qhat1)", "der(qhat2)"), "dvhat": ("der(vhat1)", "der(vhat2)")},
    ),
}


def dependencies(model: str) -> dict[str, list[str]]:
    """The inputs and states each derivative and event indicator of ``model`` depends on.

    Read from the structural sparsity of the CasADi Function the FMU evaluates, so the
    ``dependencies`` the model description declares are those of the generated C.

    Examples
    --------
    >>> d = dependencies("RectangularBilliard")
    >>> d["der(q1)"], d["der(dq2)"], d["z_R"]
    (['dq1'], ['u2'], ['q1', 'u1'])
    """
    make, knowns, unknowns = _STRUCTURE[model]
    f = make()
    out: dict[str, list[str]] = {}
    for name_out, rows in unknowns.items():
        deps: list[set[str]] = [set() for _ in rows]
        for name_in, cols in knowns.items():
            sp = f.sparsity_jac(name_in, name_out)
            for i, j in zip(*sp.get_triplet(), strict=True):
                deps[i].add(cols[j])
        order = [c for cols in knowns.values() for c in cols]
        for row, d in zip(rows, deps, strict=True):
            out[row] = sorted(d, key=order.index)
    return out


#: model name -> (the CasADi Functions generated into its C file, file stem)
GENERATED = {
    "UnfoldingController": (
        lambda: [S.controller_step_function("unfolding"), S.observer_coefficients_function(), controller_me_function(),
                 controller_me_fwd_function()],
        "unfolding_controller_casadi",
    ),
    "RectangularBilliard": (
        lambda: [plant_function(), plant_fwd_function(), impact_function(), S.zoh_segment_function()],
        "billiard_plant_casadi",
    ),
}

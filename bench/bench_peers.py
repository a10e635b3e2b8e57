"""Our solvers against heyoka and scipy on the same closed-loop runs, side by side in one process.

The peers, each given the same closed loop written by hand (kept here, not in the package):

* heyoka: the ball in P, the impacts as terminal events whose callback reflects the normal
  velocity (``v -> -e v``) and flips the copy's sign ``s`` and offset ``c`` (runtime
  parameters of the compiled integrator), controller (4) and the observer on P_inf;
* scipy: ``solve_ivp`` (DOP853, rtol = atol = 1e-12) with terminal events, restarted at each
  impact (the baseline of ``bench_simulate.py``, with restitution and any reference).

Ours: ``simulate(s, method="exact")`` (the closed form), the hybrid model on its two CasADi
engines (``simulate_hybrid(s, engine="compiled")``, the default of ``method="hybrid"``: the
model's generated C in a compiled event loop; ``engine="cvodes"``: CVODES events) and
``method="heyoka"`` (the same hybrid model compiled into heyoka's Taylor
integrator), and that engine's integration alone (the states on the grid and the event log,
as the peers return them, without building the result: the force, the reference, the
folded positions and the impact records on the grid).

Each method runs best-of-N after one untimed run (which builds the compiled models; building
is excluded), in interleaved rounds (each method once per round), so that the load of a
shared machine weighs on all alike.  Printed per scenario and method: the best time, its ratio to the hand-written
heyoka, the max |q_inf - q_inf(closed form)| over the grid (where the closed form does not
apply, e < 1 or a reference that is not a free ball: against the hand-written heyoka, marked
"vs peer") and the number of impacts.

``--warm`` runs each method's repeats back to back instead, in a loop of its own (warm caches,
as in a sweep of many runs of one method): the Python around a compiled core costs less
there than between other methods, a compiled integrator about the same.

Run: ``.venv/bin/python bench/bench_peers.py [--repeat N] [--only NAME ...] [--markdown] [--warm]``.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, UnfoldedReference, paper_example, simulate
from billiard_unfolding.hybrid import simulate_hybrid
from scipy.integrate import solve_ivp


def scenarios() -> dict[str, Scenario]:
    table = Table(2.0, 1.5)
    two = Scenario(table, FreeBallReference(table, [1.5, 1.0], [0.7, -0.9]),
                   Gains((2.5, 2.0, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0)), q0=[0.5, 0.4], dq0=[0.8, 0.6],
                   copy0=(0, 0), horizon=60.0, points=601)
    wave = UnfoldedReference.from_position(table, lambda t: [1.0 + 0.7 * t + 0.3 * ca.sin(t), 0.75 - 0.9 * t])
    return {
        "2x1.5 T=60": two,
        "3x1 T=2000": paper_example(horizon=2000.0, points=2001),
        "paper T=100": paper_example(),
        "2x1.5 T=10^4": two.replace(horizon=1e4, points=10_001),
        "2x1.5 e=0.9": two.replace(restitution=0.9),
        "2x1.5 sine ref": two.replace(reference=wave),
    }


# --------------------------------------------------------------------------- the peers
def _reference_parts(ref):
    """The reference as (numeric y, dy, ddy of t) and, for heyoka, expressions of heyoka's time."""
    import heyoka as hy

    if isinstance(ref, FreeBallReference):
        y0, v = np.asarray(ref.start, float), np.asarray(ref.velocity, float)

        def num(t):
            return y0 + v * t, v, np.zeros_like(v)

        sym = ([y0[j] + v[j] * hy.time for j in range(2)], list(v), [0.0, 0.0])
        return num, sym
    # the sine reference of scenarios(): y = (1 + 0.7 t + 0.3 sin t, 0.75 - 0.9 t)
    def num(t):
        return (np.array([1.0 + 0.7 * t + 0.3 * np.sin(t), 0.75 - 0.9 * t]),
                np.array([0.7 + 0.3 * np.cos(t), -0.9]), np.array([-0.3 * np.sin(t), 0.0]))

    t = hy.time
    sym = ([1.0 + 0.7 * t + 0.3 * hy.sin(t), 0.75 - 0.9 * t], [0.7 + 0.3 * hy.cos(t), -0.9], [-0.3 * hy.sin(t), 0.0])
    return num, sym


class HeyokaPeer:
    """The closed loop written by hand for heyoka (compiled once per scenario, outside the timing)."""

    def __init__(self, sc: Scenario):
        import heyoka as hy

        self.sc = sc
        L, e = sc.table.lengths, sc.restitution
        g = sc.gains
        l1, l2 = g.observer[0::2], g.observer[1::2]
        k1, k2 = g.controller[0::2], g.controller[1::2]
        q = hy.make_vars("q1", "q2")
        dq = hy.make_vars("dq1", "dq2")
        qh = hy.make_vars("qh1", "qh2")
        vh = hy.make_vars("vh1", "vh2")
        c, s = [hy.par[0], hy.par[1]], [hy.par[2], hy.par[3]]
        _, (y, dy, ddy) = _reference_parts(sc.reference)
        rhs = {}
        for j in range(2):
            q_inf = c[j] + s[j] * q[j]
            a = ddy[j] + k1[j] * (dy[j] - vh[j]) + k2[j] * (y[j] - qh[j])
            rhs[q[j]] = dq[j]
            rhs[dq[j]] = s[j] * a
            rhs[qh[j]] = vh[j] + l1[j] * (q_inf - qh[j])
            rhs[vh[j]] = a + l2[j] * (q_inf - qh[j])
        self.log = []

        def wall(j, side):
            def cb(ta, d_sgn):
                st, p = ta.state, ta.pars
                st[j] = side * L[j]
                st[2 + j] = -e * st[2 + j]
                if side:
                    p[j] += 2 * p[2 + j] * L[j]
                p[2 + j] = -p[2 + j]
                self.log.append((ta.time, p[0], p[1], p[2], p[3]))
                return True
            return cb

        events = [hy.t_event(q[j] if side == 0 else L[j] - q[j], callback=wall(j, side),
                             direction=hy.event_direction.negative) for j in range(2) for side in (0, 1)]
        sys = [(v, rhs[v]) for v in (*q, *dq, *qh, *vh)]
        self.ta = hy.taylor_adaptive(sys, np.zeros(8), pars=np.zeros(4), t_events=events)

    def run(self):
        """q_inf on the grid and the impact times."""
        sc, ta = self.sc, self.ta
        c0, s0 = sc.table.copy_transform(sc.copy0)
        ta.time = 0.0
        ta.state[:] = np.concatenate([sc.q0, sc.dq0, sc.qhat0, sc.vhat0])
        ta.pars[:] = np.concatenate([c0, s0])
        ta.reset_cooldowns()
        self.log = []
        t = sc.t
        out = ta.propagate_grid(t)
        states = out[-1]
        if len(states) != len(t):
            raise RuntimeError(f"heyoka stopped: {out[0]}")
        log = np.array(self.log).reshape(-1, 5)
        held = np.vstack([np.concatenate([c0, s0])[None], log[:, 1:]])
        cs = held[np.searchsorted(log[:, 0], t, side="right")]
        hits = log[:, 0]
        return cs[:, :2] + cs[:, 2:] * states[:, :2], hits[hits < t[-1]]  # (one on T is past the run)


def scipy_peer(sc: Scenario):
    """Plant (1) + controller (4) in P with solve_ivp (DOP853), walls as terminal events, restarted at each impact."""
    L, e, g = sc.table.lengths, sc.restitution, sc.gains
    l1, l2 = np.array(g.observer[0::2]), np.array(g.observer[1::2])
    k1, k2 = np.array(g.controller[0::2]), np.array(g.controller[1::2])
    num, _ = _reference_parts(sc.reference)
    c, s = (v.copy() for v in sc.table.copy_transform(sc.copy0))

    def rhs(t, x):
        q, dq, qh, vh = x[0:2], x[2:4], x[4:6], x[6:8]
        y, dy, ddy = num(t)
        a = ddy + k1 * (dy - vh) + k2 * (y - qh)
        q_inf = c + s * q
        return np.concatenate([dq, s * a, vh + l1 * (q_inf - qh), a + l2 * (q_inf - qh)])

    events = []
    for j in (0, 1):
        for side in (0, 1):
            def ev(t, x, j=j, side=side):
                return x[j] if side == 0 else L[j] - x[j]
            ev.terminal, ev.direction = True, -1
            events.append(ev)
    t_grid = sc.t
    x = np.concatenate([sc.q0, sc.dq0, sc.qhat0, sc.vhat0])
    t0, times, out, hits = 0.0, [], [], []
    while True:
        rest = t_grid[t_grid >= t0]
        sol = solve_ivp(rhs, (t0, t_grid[-1]), x, method="DOP853", t_eval=rest, events=events, rtol=1e-12,
                        atol=1e-12)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at t = {t0}: {sol.message}")
        if len(sol.t):  # (no grid point before the next impact: sol.y is then an empty list)
            times.extend(sol.t)
            out.extend((c + s * np.asarray(sol.y)[:2].T).tolist())
        if sol.status != 1:
            break
        fired = [i for i, te in enumerate(sol.t_events) if te.size]
        te = sol.t_events[fired[0]][0]
        x = sol.y_events[fired[0]][0].copy()
        # a corner: the other axis at its wall at the same time, moving out, is hit too (solve_ivp
        # sees no crossing that starts on the restart's first point)
        for j in (0, 1):
            for side in (0, 1):
                at = abs(x[j] - side * L[j]) <= 1e-9 * L[j] and (x[2 + j] > 0 if side else x[2 + j] < 0)
                if at and 2 * j + side not in fired:
                    fired.append(2 * j + side)
        for i in fired:
            j, side = divmod(i, 2)
            x[2 + j] = -e * x[2 + j]
            if side:
                c[j] += 2 * s[j] * L[j]
            s[j] = -s[j]
            x[j] = 2 * side * L[j] - x[j]  # the mirror image: q_inf = c + s q unchanged
            hits.append(te)
        t0 = te
        if te >= t_grid[-1]:
            break
    _, first = np.unique(np.round(np.array(times), 12), return_index=True)
    hits = np.array(hits)
    return np.array(out)[first], hits[hits < t_grid[-1]]


def _engine_only(sc: Scenario):
    """The heyoka engine's integration alone (states on the grid and the event log; no result object)."""
    from billiard_unfolding.hybrid.contact import _model, _params, _state
    from billiard_unfolding.hybrid.taylor import _engine

    ref = None if isinstance(sc.reference, FreeBallReference) else sc.reference
    engine = _engine(_model("controller", ref, 1e-6, 5e-2, sc.dim), None)
    x0 = _state(sc.table, sc.q0, sc.dq0, sc.qhat0, sc.vhat0, sc.copy0)
    p = _params(sc)

    X = engine.model.state

    def run():
        xs, log = engine.integrate(x0, p, sc.t)  # (log: the event log's arrays, t, pre and post)
        q_inf = xs[:, X["c"]] + xs[:, X["s"]] * xs[:, X["q"]]
        # the impacts: per event, the axes whose copy flips or that come to rest (a corner has two)
        pre, post = log.pre, log.post
        hits = (pre[:, X["s"]] != post[:, X["s"]]) | ((pre[:, X["k"]] == 0) & (post[:, X["k"]] != 0))
        return q_inf, np.repeat(log.t, hits.sum(axis=1))

    return run


# --------------------------------------------------------------------------- timing
def measure(name: str, sc: Scenario, repeat: int, slow_repeat: int, warm: bool = False) -> list[tuple]:
    peer = HeyokaPeer(sc)
    closed_form = sc.restitution == 1.0 and isinstance(sc.reference, FreeBallReference)
    runs = {
        "heyoka (by hand)": (lambda: peer.run(), repeat),
        "scipy solve_ivp DOP853": (lambda: scipy_peer(sc), slow_repeat),
        "ours: exact": (lambda: simulate(sc, method="exact"), repeat) if closed_form else None,
        "ours: hybrid (compiled loop)": (lambda: simulate_hybrid(sc, engine="compiled"), repeat),
        "ours: hybrid (CVODES)": (lambda: simulate_hybrid(sc, engine="cvodes"), slow_repeat),
        "ours: heyoka engine": (lambda: simulate(sc, method="heyoka"), repeat),
        "  its integration alone": (_engine_only(sc), repeat),
    }
    runs = {label: spec for label, spec in runs.items() if spec is not None}
    # interleaved: round after round, each method once (the slow ones in their first rounds only),
    # so that the load of a shared machine weighs on every method alike; the best round counts
    outs = {label: fn() for label, (fn, _) in runs.items()}  # untimed: builds and caches compiled models
    best = dict.fromkeys(runs, np.inf)
    rounds = max(n for _, n in runs.values())
    # warm: each method's runs back to back instead (its own loop: warm caches, as a user's sweep sees them)
    order = ([(r, label) for label in runs for r in range(rounds)] if warm
             else [(r, label) for r in range(rounds) for label in runs])
    for r, label in order:
        fn, n = runs[label]
        if r < n:
            t0 = time.perf_counter()
            outs[label] = fn()
            best[label] = min(best[label], time.perf_counter() - t0)
    results = {}
    for label, out in outs.items():
        if isinstance(out, tuple):
            q_inf, n_imp = out[0], len(out[1])
        else:
            q_inf, n_imp = out.q_inf, len(out.impacts)
        results[label] = (best[label], q_inf, n_imp)
    ref_label = "ours: exact" if closed_form else "heyoka (by hand)"
    q_ref = results[ref_label][1]
    t_peer = results["heyoka (by hand)"][0]
    rows = []
    for label, (t, q_inf, n_imp) in results.items():
        err = float(np.max(np.abs(q_inf - q_ref))) if label != ref_label else 0.0
        rows.append((name, label, t, t / t_peer, err, "" if closed_form else "vs peer", n_imp))
    return rows


def main(repeat: int = 7, only: list[str] | None = None, markdown: bool = False, warm: bool = False) -> list[tuple]:
    rows = []
    for name, sc in scenarios().items():
        if only and name not in only:
            continue
        slow = max(1, repeat // 3) if sc.horizon <= 100 else 1
        rows.extend(measure(name, sc, repeat, slow, warm))
    if markdown:
        print("| scenario | method | best time | / heyoka | max err q_inf | impacts |")
        print("|---|---|---|---|---|---|")
        for name, label, t, ratio, err, what, n in rows:
            print(f"| {name} | {label} | {_t(t)} | {ratio:.2f} | {err:.1e}{' ' + what if what and err else ''} | {n} |")
    else:
        print(f"{'scenario':16s} {'method':24s} {'best s':>10s} {'/heyoka':>8s} {'max err q_inf':>14s} {'impacts':>8s}")
        for name, label, t, ratio, err, what, n in rows:
            print(f"{name:16s} {label:24s} {t:10.5f} {ratio:8.2f} {err:14.2e} {n:8d} {what if err else ''}")
    return rows


def _t(t: float) -> str:
    return f"{t * 1e3:.2f} ms" if t < 1 else f"{t:.2f} s"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="best of N (the slow methods: N // 3; long runs: 1)")
    ap.add_argument("--only", nargs="*", help="scenario names to run (default: all)")
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    ap.add_argument("--warm", action="store_true",
                    help="run each method's repeats back to back (warm caches) instead of in interleaved rounds")
    args = ap.parse_args()
    main(args.repeat, args.only, args.markdown, args.warm)

"""The sampled-data closed loop at compiled speed: the CasADi-generated steps in a C loop.

:func:`library` generates C from the Functions of :mod:`billiard_unfolding.sampled` (the
three controller steps and the plant's ``billiard_zoh_segment``), compiles it with the
plant step loop ``fmu/RectangularBilliard/zoh.c`` (the plant FMU's own) and the scenario
loop ``fmu/studies/sampled_loop.c`` into one shared library, and loads it with
:mod:`ctypes`.  The library is cached under ``$BILLIARD_NATIVE_DIR`` (default
``~/.cache/billiard-unfolding/native``) in a folder named by the digest of its sources,
so it is built once per machine and version (about a second) and shared by processes
(Dask workers included).

:func:`run_sampled` advances many scenarios of one controller and one sampling period
together and returns the sample-by-sample record of each.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import sampled as S

__all__ = ["REC", "NativeError", "SampledRecord", "library", "run_sampled", "zoh_step"]

#: Columns of the per-sample record (``sampled_loop.c``).
REC = {n: i for i, n in enumerate(("q1", "q2", "dq1", "dq2", "copy1", "copy2", "contact1", "contact2", "u1", "u2",
                                   "qhat1", "qhat2", "vhat1", "vhat2", "qinf1", "qinf2", "ccopy1", "ccopy2",
                                   "e_hat"))}
#: Why a scenario stopped (``status`` codes of ``sampled_run``).
STATUS = {
    1: f"more than {S.MAX_SEGMENTS} impacts in one sampling period",
    2: "a CasADi-generated function failed",
    3: "the plant state became non-finite",
    4: "the controller returned a non-finite force (non-finite parameters or state?)",
    5: "the reference crossed more than one edge per axis in one sampling period (|vy_j| h >= L_j)",
    6: "unknown controller",
}


class NativeError(RuntimeError):
    """The compiled loop cannot be built (no C compiler, compile error)."""


def _generated_c() -> str:
    from .fmu.build import generated_c

    return generated_c("sampled_casadi.c", [*(S.controller_step_function(name) for name in S.CONTROLLERS),
                                            S.observer_coefficients_function(), S.zoh_segment_function()])


def _sources() -> dict[str, bytes]:
    from .fmu.build import source_dir
    from .fmu.equations import layout_header

    src = source_dir()
    return {
        "zoh.h": (src / "RectangularBilliard" / "zoh.h").read_bytes(),
        "zoh.c": (src / "RectangularBilliard" / "zoh.c").read_bytes(),
        "sampled_loop.c": (src / "studies" / "sampled_loop.c").read_bytes(),
        "sampled_casadi.c": _generated_c().encode(),
        "sampled_layout.h": layout_header().encode(),
    }


@lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The compiled loop (built into the cache on first use), with its ``ctypes`` signatures."""
    from .fmu.build import cached_loop_library, native_cache_dir

    so = cached_loop_library(native_cache_dir(), _sources(), "libsampled.so", "the sampled loop", NativeError)
    lib = ctypes.CDLL(str(so))
    dp = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    lp = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
    ip = np.ctypeslib.ndpointer(dtype=np.int32, flags="C_CONTIGUOUS")
    lib.sampled_run.restype = ctypes.c_int
    lib.sampled_run.argtypes = [ctypes.c_int, ctypes.c_long, ctypes.c_long, ctypes.c_double, dp, dp, dp, dp, dp,
                                dp, ctypes.c_int, dp, ctypes.c_long, lp, ip, dp]
    lib.sampled_zoh_step.restype = ctypes.c_int
    lib.sampled_zoh_step.argtypes = [dp, dp, dp, dp, dp, ctypes.c_double, ctypes.c_double, dp, ctypes.c_long,
                                     ctypes.POINTER(ctypes.c_long), ctypes.POINTER(ctypes.c_double)]
    if lib.sampled_nrec() != len(REC):
        raise NativeError("the compiled loop's record layout does not match billiard_unfolding.native.REC")
    return lib


@dataclass(frozen=True)
class SampledRecord:
    """What :func:`run_sampled` returns for a batch of ``S`` scenarios and ``N + 1`` samples.

    ``rec`` is ``(S, N + 1, len(REC))`` (columns :data:`REC`: the plant at each sample, the
    force applied from it, the controller's observer before the sample, its rebuilt
    ``q_inf`` and copy); ``events[s]`` the impacts of scenario ``s`` as rows ``(t, edge,
    v1_before, v2_before, v1_after, v2_after)`` with ``edge`` 0..3 = R, T, L, B;
    ``status[s]`` 0 or a key of :data:`STATUS`, ``t_fail[s]`` when it stopped.
    """

    t: np.ndarray
    rec: np.ndarray
    events: tuple[np.ndarray, ...]
    status: np.ndarray
    t_fail: np.ndarray

    def error(self, s: int) -> str:
        """Empty, or why scenario ``s`` stopped."""
        code = int(self.status[s])
        if code == 0:
            return ""
        msg = f"{STATUS.get(code, f'error {code}')} (t = {self.t_fail[s]:.6g})"
        if code == 1:  # say which of its two causes: the state at the last sample before it stopped
            k = int(np.clip(np.searchsorted(self.t, self.t_fail[s], side="right") - 1, 0, self.t.size - 1))
            ok = np.nonzero(np.all(np.isfinite(self.rec[s, : k + 1, [2, 3, 8, 9]]), axis=0))[0]
            if ok.size:
                r = self.rec[s, int(ok[-1])]
                msg += (f"; at the last sample t = {self.t[int(ok[-1])]:.6g}: |dq| = {np.max(np.abs(r[2:4])):.3g}, "
                        f"|u| = {np.max(np.abs(r[8:10])):.3g} (a fast ball: the force grew without bound, from "
                        "noise_std, gains or no saturation; a ball near rest chatters on an edge: increase "
                        "rest_velocity)")
        return msg


def run_sampled(controller: str, h: float, n_steps: int, cpar: np.ndarray, cx0: np.ndarray, plant0: np.ndarray,
                ppar: np.ndarray, noise: np.ndarray, max_events: int = 2048, light: bool = False) -> SampledRecord:
    """Run ``S`` scenarios of ``controller`` at period ``h`` for ``n_steps`` periods (compiled).

    ``cpar`` ``(S, NP)`` and ``cx0`` ``(S, NX)`` are the controller's parameters and initial
    state (:func:`~billiard_unfolding.sampled.parameters`,
    :func:`~billiard_unfolding.sampled.initial_state`); ``plant0`` ``(S, 8)`` the plant's
    ``q, dq, contact, copy``; ``ppar`` ``(S, 4)`` its ``L1, L2, e, v_rest``; ``noise``
    ``(S, n_steps + 1, 2)`` what is added to each position sample.  Events beyond
    ``max_events`` per scenario are counted, and the batch re-run with room for them.
    ``light=True`` records only ``q1, q2, u1, u2`` (columns 0-3 of ``rec``: what the sweep
    metrics need).
    """
    if controller not in S.CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(S.CONTROLLERS)}, got {controller!r}")
    lib = library()
    ns = int(cpar.shape[0])
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (cpar, cx0, plant0, ppar, noise)]
    shapes = [(ns, S.NP), (ns, S.NX), (ns, 8), (ns, 4), (ns, n_steps + 1, 2)]
    for a, shp, name in zip(arrays, shapes, ("cpar", "cx0", "plant0", "ppar", "noise"), strict=True):
        if a.shape != shp:
            raise ValueError(f"{name} must have shape {shp}, got {a.shape}")
    rec = np.empty((ns, n_steps + 1, 4 if light else len(REC)))
    while True:
        ev = np.empty((ns, max_events, 6))
        n_ev = np.zeros(ns, dtype=np.int64)
        status = np.zeros(ns, dtype=np.int32)
        t_fail = np.zeros(ns)
        lib.sampled_run(list(S.CONTROLLERS).index(controller), ns, int(n_steps), float(h), *arrays, rec,
                        int(light), ev, int(max_events), n_ev, status, t_fail)
        if n_ev.max(initial=0) <= max_events:
            break
        max_events = int(n_ev.max())
    for s in np.nonzero(status)[0]:  # from the sample the failure happened at or after: nothing recorded
        rec[s, int(np.ceil(t_fail[s] / h - 1e-9)) if np.isfinite(t_fail[s]) else 0:] = np.nan
    events = tuple(ev[s, : n_ev[s]].copy() for s in range(ns))
    return SampledRecord(np.arange(n_steps + 1) * h, rec, events, status, t_fail)


_ZOH_ERRORS = {1: STATUS[1] + " (a very fast ball, or chattering on an edge: increase rest_velocity)",
               2: STATUS[2], 3: STATUS[3]}


def zoh_step(q, dq, u, table_lengths, e: float = 1.0, h: float = 0.01, contact=(0, 0), copy=(0, 0),
             t0: float = 0.0, rest_velocity: float = 1e-6, max_events: int = 4096):
    """One zero-order-hold step of the plant (the compiled ``billiard_zoh_step`` of the plant FMU).

    Returns ``(q, dq, contact, copy, events)`` after ``h`` under the held force ``u``;
    ``events`` rows ``(t, edge, v1_before, v2_before, v1_after, v2_after)``, ``edge`` 0..3 =
    R, T, L, B.

    Examples
    --------
    >>> q, dq, k, c, ev = zoh_step([0.5, 0.5], [1.0, 0.0], [0.0, 0.0], (1.0, 1.0), h=1.0)
    >>> q.tolist(), dq.tolist(), c.tolist(), ev[:, :2].tolist()
    ([0.5, 0.5], [-1.0, 0.0], [1, 0], [[0.5, 0.0]])
    """
    from ._validate import finite_number, finite_vector, positive, restitution
    from .tables import Table

    L = finite_vector("table_lengths", table_lengths, 2)
    tab = Table(*L)
    q = tab.check_in_table("q", finite_vector("q", q, 2))
    dq = finite_vector("dq", dq, 2)
    u = finite_vector("force u", u, 2)
    e = restitution(e)
    h = positive("step h", h)
    t0 = finite_number("step start t0", t0)
    rest_velocity = positive("rest_velocity", rest_velocity)
    contact = finite_vector("contact", contact, 2)
    if not np.all(np.isin(contact, (-1.0, 0.0, 1.0))):
        raise ValueError(f"contact must be two of -1, 0, 1 (per axis: edge 0, none, edge L), got {contact.tolist()}")
    copy = tab.check_copy("copy", copy)
    if isinstance(max_events, bool) or not float(max_events).is_integer() or max_events < 1:
        raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
    max_events = int(max_events)
    lib = library()
    x = np.ascontiguousarray(np.r_[q, dq])
    k = np.ascontiguousarray(np.asarray(contact, float))
    c = np.ascontiguousarray(np.asarray(copy, float))
    uu = np.ascontiguousarray(u)
    par = np.ascontiguousarray(np.array([*L, e, rest_velocity], float))
    while True:
        ev = np.empty((max_events, 6))
        n = ctypes.c_long(0)
        tr = ctypes.c_double(0.0)
        z = lib.sampled_zoh_step(x, k, c, uu, par, float(t0), float(h), ev, max_events, ctypes.byref(n),
                                 ctypes.byref(tr))
        if n.value <= max_events:
            break
        max_events = n.value
        x[:] = np.r_[q, dq]
        k[:], c[:] = np.asarray(contact, float), np.asarray(copy, float)
    if z != 0:
        raise RuntimeError(f"plant step stopped at t = {tr.value:.6g}: {_ZOH_ERRORS.get(z, z)}")
    return x[:2].copy(), x[2:].copy(), k.astype(int), c.astype(int), ev[: n.value].copy()

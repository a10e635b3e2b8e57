"""Studies beyond the paper: robustness sweeps on Dask and a controller comparison.

* :func:`simulate_sampled` - the closed loop with a sampled-data controller (zero-order
  hold, noisy position samples, saturation, restitution e <= 1);
* :mod:`.controllers` - the unfolding controller (4), the naive controller in P and the
  mirror-based controller of Forni, Teel and Zaccarian (2013), all sampled;
* :class:`SweepSpec` - a TOML sweep specification (grid and/or seeded random sample);
* :func:`run_scenario`, :func:`run_sweep` - one scenario's metrics, a whole sweep on
  ``dask.distributed`` with resumable part files;
* :func:`metrics` - converged, convergence time, final error, peak ``|u|``, impact count.

The command line is ``billiard-unfolding sweep SPEC.toml`` and ``billiard-unfolding compare``.

The sweeps need the ``studies`` extra (``pip install 'billiard-unfolding[studies]'``: Dask,
pandas, pyarrow, tqdm).  The sweep engine, the only module that imports them at the top, is
imported on first use of its names, so that importing this package (the command line does,
to list ``sweep`` and ``compare``) works without the extra.
"""

from __future__ import annotations

from .controllers import CONTROLLERS
from .metrics import TOLERANCE, metrics
from .sampled import simulate_sampled, simulate_sampled_batch
from .spec import SweepSpec, load_spec

__all__ = ["CONTROLLERS", "TOLERANCE", "SweepRun", "SweepSpec", "load_spec", "metrics",
           "run_batch", "run_scenario", "run_sweep", "simulate_sampled", "simulate_sampled_batch"]

_ENGINE = ("SweepRun", "run_batch", "run_scenario", "run_sweep")


def __getattr__(name: str):
    if name in _ENGINE:
        from . import engine

        return getattr(engine, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

"""SymPy checks of the tables beyond the rectangle (issue 13): group, cell, fold, Theorem 2, torus.

Thin script: the claims live in :mod:`billiard_unfolding.derivations.shapes` (so that the
installed ``billiard-unfolding verify --shapes`` runs them too). ``python derivations/shapes.py``
prints the verdicts; ``main()`` returns the results.
"""

from functools import partial

from billiard_unfolding.derivations import run_group
from billiard_unfolding.derivations.shapes import CLAIMS

main = partial(run_group, CLAIMS)

if __name__ == "__main__":
    main()

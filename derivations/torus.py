"""SymPy checks of the torus of Section 4: map (5), Lemmas 1, 2, Proposition 1, geodesics (prints them)."""

from functools import partial

from billiard_unfolding.derivations import run_group
from billiard_unfolding.derivations.torus import CLAIMS

main = partial(run_group, CLAIMS)  # the claims live in the package, so that `billiard-unfolding verify` runs them

if __name__ == "__main__":
    main()

"""SymPy checks of the impact law (1a)/(1b) and the unfolded dynamics (2) (this script prints them)."""

from functools import partial

from billiard_unfolding.derivations import run_group
from billiard_unfolding.derivations.impacts import CLAIMS

main = partial(run_group, CLAIMS)  # the claims live in the package, so that `billiard-unfolding verify` runs them

if __name__ == "__main__":
    main()

"""SymPy checks of the data of the Section 5 example (this script prints them)."""

from functools import partial

from billiard_unfolding.derivations import run_group
from billiard_unfolding.derivations.example import CLAIMS

main = partial(run_group, CLAIMS)  # the claims live in the package, so that `billiard-unfolding verify` runs them

if __name__ == "__main__":
    main()

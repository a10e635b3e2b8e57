"""SymPy checks of the table and its maps: edges, Theorem 1, P_inf -> P4 -> P (this script prints them)."""

from functools import partial

from billiard_unfolding.derivations import run_group
from billiard_unfolding.derivations.table_maps import CLAIMS

main = partial(run_group, CLAIMS)  # the claims live in the package, so that `billiard-unfolding verify` runs them

if __name__ == "__main__":
    main()

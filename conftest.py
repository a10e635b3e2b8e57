"""Collection rules for the whole checkout: the heyoka engine's doctests need the optional heyoka package."""

import importlib.util

# without heyoka (the peers extra) the doctests of the heyoka engine are not collected;
# tests/test_heyoka_engine.py skips itself with the reason
collect_ignore = [] if importlib.util.find_spec("heyoka") else ["toolkit/billiard_unfolding/hybrid/taylor.py"]

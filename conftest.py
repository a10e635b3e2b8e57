"""Collection rules for the whole checkout: the heyoka engine's doctests need the optional heyoka package."""

try:  # heyoka is the peers extra; without it the doctests of the heyoka engine are not collected
    import heyoka  # noqa: F401

    collect_ignore: list[str] = []
except ImportError:  # (tests/test_heyoka_engine.py skips itself with the reason)
    collect_ignore = ["toolkit/billiard_unfolding/hybrid/taylor.py"]

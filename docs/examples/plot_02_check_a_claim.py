"""
Check one claim of the paper and print its evidence
===================================================

Every claim of the paper is a function that returns a verdict
(:class:`~billiard_unfolding.derivations.ClaimResult`): SymPy computes the residual of the
statement as printed, gives a counterexample when it fails, and verifies the correction.
Here: Lemma 1, the implicit equation of the torus, and Theorem 2, the error dynamics.
The command line does the same with ``billiard-unfolding verify --only lemma1_implicit``.
"""

from billiard_unfolding.derivations import CLAIM_IDS, format_table, run_claims

print("claims:", ", ".join(CLAIM_IDS))

(lemma1,) = run_claims(only=["lemma1_implicit"])
print("where:       ", lemma1.equation)
print("verdict:     ", lemma1.verdict)
print("evidence:    ", lemma1.evidence)
print("counterexample:", lemma1.counterexample["note"])
print("correction:  ", lemma1.correction)
print("correction verified symbolically:", lemma1.correction_verified)

# %%
# A claim that holds as printed has residual ``0``:

(thm2,) = run_claims(only=["theorem2_error_dynamics"])
print(thm2.equation, "-", thm2.verdict, "- residual:", thm2.residual)
print(thm2.evidence)

# %%
# All results at once, as ``verify`` prints them (the :ref:`errata` page is generated
# from the same results when this site is built):

print(format_table(run_claims(), width=110))

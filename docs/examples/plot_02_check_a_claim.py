"""
Check one claim of the paper and print its evidence
===================================================

Every claim of the paper is a function that returns a verdict
(:class:`~billiard_unfolding.derivations.ClaimResult`): SymPy computes the residual of the
statement as printed, gives a counterexample when it fails, and verifies the correction.
Here: Lemma 1, the implicit equation of the torus, and Theorem 2, the error dynamics.
The command line does the same with ``billiard-unfolding verify --only lemma1_implicit``.
"""

import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from billiard_unfolding import Table, torus_implicit, torus_map
from billiard_unfolding.derivations import CLAIM_IDS, corrected_inputs, format_table, run_claims
from billiard_unfolding.derivations.torus import lemma1_implicit
from billiard_unfolding.torus import radii


def say(label, text):
    print(textwrap.fill(f"{label}: {text}", 86, subsequent_indent="    "))


say("claims", ", ".join(CLAIM_IDS))
(lemma1,) = run_claims(only=["lemma1_implicit"])
say("where", lemma1.equation)
say("verdict", lemma1.verdict)
say("evidence", lemma1.evidence)
say("counterexample", lemma1.counterexample["note"])
say("correction", lemma1.correction)
say("correction verified symbolically", lemma1.correction_verified)

# %%
# The same finding with numbers: on points ``X(q)`` of the torus (5) of the paper's table,
# the corrected ``g`` (:func:`~billiard_unfolding.torus_implicit`) vanishes and the printed
# one, typed here from the statement above, does not (except where ``y = 0``).

table = Table(3.0, 1.0)
R, r = radii(table)
s = np.linspace(0.0, 1.0, 400)
q = np.column_stack([2 * table.L1 * s, 0.3 + 2 * table.L2 * s])  # a line across P4
x, y, z = torus_map(table, q).T
g_printed = (x**4 + 2 * x**2 * y**2 + 2 * x**2 * z**2 + (-2 * R**2 - 2 * r**2) * x**2 + y**4 + r**4
             + 2 * y**2 * z**2 + (R**2 - 2 * r**2 - 2) * y**2 + z**4 + (2 * R**2 - 2 * r**2) * z**2
             + R**4 - 2 * R**2 * r**2)
g_true = torus_implicit(table, np.column_stack([x, y, z]))
print(f"max |g_printed| = {np.max(np.abs(g_printed)):.3f}, max |g_corrected| = {np.max(np.abs(g_true)):.1e}")
print(f"g_printed - g_corrected = y^2 (3 R^2 - 2): max deviation "
      f"{np.max(np.abs(g_printed - g_true - y**2 * (3 * R**2 - 2))):.1e}")

fig, ax = plt.subplots(figsize=(7, 3.2))
ax.plot(s, g_printed, label="g as printed (Lemma 1)")
ax.plot(s, g_true, "--", label="g corrected")
ax.set(xlabel="position along the line q(s) in P4", ylabel="g(X(q(s)))", title="Lemma 1 on points of the torus")
ax.legend()
fig.tight_layout()
out = Path("out") / "claims"
out.mkdir(parents=True, exist_ok=True)
fig.savefig(out / "lemma1.png", dpi=110)
plt.close(fig)

# %%
# Each claim function takes the formula it checks (by default the form as printed) and
# computes its verdict, residual and counterexample from what it was given. Fed the
# corrected ``g`` (:func:`~billiard_unfolding.derivations.corrected_inputs`), Lemma 1 holds,
# and its evidence says why:

fixed = lemma1_implicit(*corrected_inputs()["lemma1_implicit"])
say("fed the corrected g", f"{fixed.verdict}, residual {fixed.residual}")
say("evidence", fixed.evidence)

# %%
# A claim that holds as printed has residual ``0``. Theorem 2 reads the law (4) from the
# package's own CasADi Function (:func:`~billiard_unfolding.controller_function`, the one
# the simulators call), replayed with SymPy operands:

(thm2,) = run_claims(only=["theorem2_error_dynamics"])
say(thm2.equation, f"{thm2.verdict}, residual {thm2.residual}")
say("evidence", thm2.evidence)

# %%
# All results at once, as ``verify`` prints them (the :ref:`errata` page is generated
# from the same results when this site is built):

print(format_table(run_claims(), width=110))

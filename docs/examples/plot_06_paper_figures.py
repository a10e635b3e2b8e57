"""
The six figures of the paper
============================

The figure scripts of ``paper_repro/`` (one thin ``main(out_dir)`` per figure, the same
ones ``billiard-unfolding reproduce`` runs) imported by
:func:`~billiard_unfolding.repro.load_figure` and run here; each returns its caption and
the numbers behind the figure.
"""

import textwrap
from pathlib import Path

from billiard_unfolding.repro import FIGURES, load_figure

out = Path("out") / "paper"


def show(name, **options):
    res = load_figure(name).main(out, **options)
    print(textwrap.fill(f"{res['figure']} - {res['caption']}", 86))
    for key, value in res["numbers"].items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(textwrap.fill(f"{key}: {text}", 86, initial_indent="  ", subsequent_indent="    "))


# %%
# Fig. 1: one impact of a free ball, the angle of incidence equals the angle of reflection.
show(FIGURES[0])

# %%
# Fig. 2: the reflected copies of the table and a straight line through them.
show(FIGURES[1])

# %%
# Fig. 3: that line folded back into the table, copy by copy.
show(FIGURES[2])

# %%
# Fig. 4: the four-table P4 and its identifications.
show(FIGURES[3])

# %%
# Fig. 5: the line on the torus (5).
show(FIGURES[4])

# %%
# Fig. 6: Section 5 in closed loop.
show(FIGURES[5])

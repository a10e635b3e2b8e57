"""What the figure scripts share: the tables and the lines they draw (one place)."""

from billiard_unfolding.shapes import make_shape

#: shape -> (line start in P, line velocity, duration) for the tiling and torus figures
LINES = {
    "equilateral": ((0.3, 0.2), (1.0, 0.43), 4.2),
    "right-isosceles": ((0.2, 0.1), (1.0, 0.37), 4.5),
    "30-60-90": ((0.4, 0.2), (1.0, 0.55), 5.0),
}
TRIANGLES = tuple(LINES)
#: gains with a simple dominant eigenvalue -1 per axis (observer s^2+3s+2, controller s^2+5s+6),
#: so the decay is a pure exponential with the predicted rate 1
TRACKING_GAINS = (3.0, 2.0, 5.0, 6.0)


def table(name):
    return make_shape(name, 1.0)

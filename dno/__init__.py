"""DNO: the motion data model (motion/), the prior (prior/), optimisation through it (optim/) and
evaluation (evaluation/). No GL and no GUI imports."""

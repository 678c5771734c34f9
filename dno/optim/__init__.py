"""Optimisation through the prior: DNO, the criteria, latent Gauss-Newton steps, the paper's tasks
and their baselines."""

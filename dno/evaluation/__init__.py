"""Evaluation: motion metrics (FID, skating, jitter, ...) and the paper's task evaluation."""

"""Judging fused skeletons: metrics against ground truth, the baselines a user would
otherwise reach for, figures, tables and the summary of a recording."""

"""Fusion: the pipeline stages that turn camera observations into one skeleton per person."""

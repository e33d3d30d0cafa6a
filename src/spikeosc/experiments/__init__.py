"""Experiments: reaching (and later the sweep and drawing), metrics, figures and outputs."""

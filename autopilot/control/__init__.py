"""Discrete-time controllers from the paper and the loops built on them."""

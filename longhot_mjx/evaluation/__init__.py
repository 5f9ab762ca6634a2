"""Evaluation of methods on episode sets into the paper's metrics (host-driven, policies in jit)."""

"""Optimisation: what is optimised (Jacobians or vertex offsets), the views of an iteration, the step size, the step."""

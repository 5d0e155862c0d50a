"""Optimisation: the views of an iteration, the total loss (the guidance's terms and the identity
regulariser), the step size and the step. What is optimised is ``mideform.parameterization``."""

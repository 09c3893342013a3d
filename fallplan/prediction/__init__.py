"""Prediction: exact GPs, goal-conditioned motion models, intent estimation, trajectory sampling."""

from fallplan.prediction.gp import ExactGP

__all__ = ["ExactGP"]

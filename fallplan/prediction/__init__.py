"""Prediction: exact GPs, goal-conditioned motion models, intent estimation, trajectory sampling."""

from fallplan.prediction.field import CachedField
from fallplan.prediction.gp import ExactGP
from fallplan.prediction.intent import IntentEstimator
from fallplan.prediction.motion_model import MotionModel
from fallplan.prediction.sampler import Prediction, TrajectorySampler

__all__ = ["CachedField", "ExactGP", "IntentEstimator", "MotionModel", "Prediction", "TrajectorySampler"]

"""The fall-score model: environment factors, baseline map and motion factors (no Drake)."""

from fallplan.fallrisk.model import (
    ACTIVITY_NAMES,
    SIT_TO_STAND,
    STAND_TO_SIT,
    STANDING,
    WALKING,
    FactorLayers,
    FallGrid,
    FallRiskModel,
    FallRiskParameters,
    TabulatedFallRisk,
)

__all__ = [
    "ACTIVITY_NAMES",
    "SIT_TO_STAND",
    "STANDING",
    "STAND_TO_SIT",
    "WALKING",
    "FactorLayers",
    "FallGrid",
    "FallRiskModel",
    "FallRiskParameters",
    "TabulatedFallRisk",
]

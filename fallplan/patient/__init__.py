"""Patient motion: the supplement's trajectory optimisation, activities, and datasets."""

from fallplan.patient.config import AIDED, UNAIDED, GeneratorConfig, ModeConfig
from fallplan.patient.generator import PatientMotionGenerator

__all__ = ["AIDED", "UNAIDED", "GeneratorConfig", "ModeConfig", "PatientMotionGenerator"]

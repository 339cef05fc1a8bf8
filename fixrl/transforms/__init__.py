"""Transforms: image preprocessing, anomaly detection and the reward terms (SII-C)."""

from fixrl.transforms.anomaly import AnomalyDetection
from fixrl.transforms.grayscale import DownsampleGray
from fixrl.transforms.reward import FixationReward, VergencePenalty

__all__ = ["AnomalyDetection", "DownsampleGray", "FixationReward", "VergencePenalty"]

"""Transforms: preprocessing, anomaly detection, reward terms, GP filter (SII-C)."""

from fixrl.transforms.anomaly import AnomalyDetection
from fixrl.transforms.detection_change import DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.grayscale import DownsampleColor, DownsampleGray, FoveatedGray
from fixrl.transforms.reward import FixationReward, VergencePenalty
from fixrl.transforms.reward_median import RewardMedianFilter

__all__ = [
    "AnomalyDetection",
    "DetectionChange",
    "DownsampleColor",
    "DownsampleGray",
    "FixationReward",
    "FoveatedGray",
    "GPOutlierFilter",
    "RewardMedianFilter",
    "VergencePenalty",
]

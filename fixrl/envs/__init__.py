"""Simulation: the MuJoCo stereo head world and its TorchRL / gymnasium envs."""

from fixrl.envs.objects import ObjectSpec, load_object_set
from fixrl.envs.simulator import HeadConfig, StereoHeadSim
from fixrl.envs.stereo_fixation import StereoFixationEnv

__all__ = ["HeadConfig", "ObjectSpec", "StereoFixationEnv", "StereoHeadSim", "load_object_set"]

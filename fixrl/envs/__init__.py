"""Simulation: the MuJoCo stereo head world and its TorchRL / gymnasium envs."""

import gymnasium

from fixrl.envs.gym_env import GYM_ENTRY_POINT, GYM_ID, GymStereoFixationEnv
from fixrl.envs.objects import ObjectSpec, load_object_set
from fixrl.envs.scene_variation import SceneChange, SceneConfig
from fixrl.envs.simulator import HeadConfig, StereoHeadSim
from fixrl.envs.stereo_fixation import StereoFixationEnv

# Guarded: re-importing (e.g. importlib.reload, spawned workers) must not re-register.
if GYM_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ID, entry_point=GYM_ENTRY_POINT)

__all__ = [
    "GYM_ID",
    "GymStereoFixationEnv",
    "HeadConfig",
    "ObjectSpec",
    "SceneChange",
    "SceneConfig",
    "StereoFixationEnv",
    "StereoHeadSim",
    "load_object_set",
]

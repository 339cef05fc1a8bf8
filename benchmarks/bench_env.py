"""Env steps/s with random actions vs a bare MuJoCo loop.

    python benchmarks/bench_env.py [--steps 500] [--repeats 11] [--image-size 200]

Prints ONE JSON line: ``env_steps_per_s`` (``StereoFixationEnv`` through
``EnvBase.step_and_maybe_reset``, two renders per step, resets included),
``bare_steps_per_s`` (a plain ``mujoco.Renderer`` loop rendering the same two cameras
of the same model after setting qpos) and their ``ratio``: medians over repeats, the
two loops interleaved; ``ratio`` is the median of the per-repeat ratios (each pair
runs back to back, under the same load from other processes).
Targets: >= 250 env steps/s and ratio >= 0.85 at 200 x 200.

``bench_env_steps(env, n)`` takes any TorchRL env, e.g. the env wrapped in the
reward transforms, so that later benchmarks reuse it.
"""

from __future__ import annotations

import os

# mujoco.Renderer picks its GL backend at `import mujoco`, which sorts before fixrl
os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from fixrl.cli import parse  # noqa: E402
from fixrl.envs import StereoFixationEnv  # noqa: E402
from fixrl.envs.scene import HEAD_GROUP, OBJECT_GROUP  # noqa: E402
from fixrl.envs.simulator import CAMERAS, JOINT_NAMES  # noqa: E402
from fixrl.options import PositiveInt  # noqa: E402


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_env.py``."""

    steps: PositiveInt = 500
    """Steps per repeat."""
    repeats: PositiveInt = 11
    """Repeats (median)."""
    image_size: PositiveInt = 200
    """Camera image side (px)."""
    threads: PositiveInt = 1
    """torch threads."""


def bench_env_steps(env: EnvBase, n: int, *, warmup: int = 20) -> float:
    """Steps/s of ``n`` random-action steps of ``env`` (resets at episode ends)."""
    td = env.reset()
    action_spec = env.action_spec  # a property that walks the output spec: once
    for i in range(warmup + n):
        if i == warmup:
            start = time.perf_counter()
        td.set("action", action_spec.rand())
        _, td = env.step_and_maybe_reset(td)
    return n / (time.perf_counter() - start)


def bench_bare_steps(
    env: StereoFixationEnv, n: int, *, warmup: int = 20, seed: int = 0
) -> float:
    """Steps/s of a bare loop: set qpos, forward kinematics, render both cameras.

    Uses ``env``'s compiled model (same scene, same object set, object placed where
    the env put it) and ``mujoco.Renderer``, the library's ordinary renderer.
    """
    model = env.sim.model
    data = mujoco.MjData(model)
    data.mocap_pos[:], data.mocap_quat[:] = (
        env.sim.data.mocap_pos,
        env.sim.data.mocap_quat,
    )
    qpos_adr = [model.jnt_qposadr[model.joint(name).id] for name in JOINT_NAMES]
    low, high = env.sim.joint_low, env.sim.joint_high
    bound = env.config.max_step_rad
    option = mujoco.MjvOption()
    option.geomgroup[HEAD_GROUP] = option.geomgroup[OBJECT_GROUP] = 0
    size = env.config.image_size
    renderer = mujoco.Renderer(model, size, size)
    rng = np.random.default_rng(seed)
    q = np.asarray(env.config.initial_joints, dtype=float)
    for i in range(warmup + n):
        if i == warmup:
            start = time.perf_counter()
        q = np.clip(q + rng.uniform(-bound, bound, 3), low, high)
        data.qpos[qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        for camera in CAMERAS:
            renderer.update_scene(data, camera, option)
            renderer.render()
    rate = n / (time.perf_counter() - start)
    renderer.close()
    return rate


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__.split("\n\n")[0])
    torch.set_num_threads(args.threads)
    env = StereoFixationEnv("train", seed=0, image_size=args.image_size)
    env_rates, bare_rates = [], []
    for _ in range(args.repeats):
        env_rates.append(bench_env_steps(env, args.steps))
        bare_rates.append(bench_bare_steps(env, args.steps))
    env.close()
    env_rate, bare_rate = statistics.median(env_rates), statistics.median(bare_rates)
    # each (env, bare) pair ran back to back under the same load from other processes
    paired = [e / b for e, b in zip(env_rates, bare_rates, strict=True)]
    result = {
        "env_steps_per_s": round(env_rate, 1),
        "bare_steps_per_s": round(bare_rate, 1),
        "ratio": round(statistics.median(paired), 3),
        "ratio_of_medians": round(env_rate / bare_rate, 3),
        "image_size": args.image_size,
        "steps": args.steps,
        "repeats": args.repeats,
        "env_all": [round(r, 1) for r in env_rates],
        "bare_all": [round(r, 1) for r in bare_rates],
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()

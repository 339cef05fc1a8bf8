"""Training iterations/s: the TorchRL recipe vs a bare PyTorch loop doing the same work.

One iteration = one env step at 200 x 200 (two renders) + the reward stack (gray,
autoencoder, detection, eqs. 7-8, vergence, Delta Det, GP filter in the TorchRL
pipeline) + one DDPG update at N_b = 16. Three loops run side by side, alternating:

- ``torchrl_async``: ddpg_filtered's own loop with its default ``AsyncCollector``
  (env + reward transforms in a worker process, updates here): the recipe's speed;
- ``torchrl_sync``: the same loop with the single-process ``Collector``;
- ``bare``: one process calling the simulator, the same gray/detection/reward
  functions and the same networks directly, with a tensor ring buffer and a
  hand-written DDPG update (same fused Adam).

``ratio`` = torchrl_sync / bare, both serial: TorchRL's assembly cost.
Medians over ``--repeats``.

    python benchmarks/bench_train.py [--steps 1500] [--repeats 3]
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from fixrl.envs.simulator import StereoHeadSim  # noqa: E402
from fixrl.models.actor_critic import (  # noqa: E402
    FixationActor,
    FixationCritic,
    NetConfig,
)
from fixrl.models.autoencoder import AutoencoderConfig, TiedAutoencoder  # noqa: E402
from fixrl.training.agent import Agent  # noqa: E402
from fixrl.training.learner_config import LearnerConfig  # noqa: E402
from fixrl.training.logs import Logs  # noqa: E402
from fixrl.training.reward_env import TrainEnvMaker  # noqa: E402
from fixrl.transforms.anomaly import kde_detect  # noqa: E402
from fixrl.transforms.grayscale import to_gray  # noqa: E402
from fixrl.transforms.reward import fixation_reward  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def load_recipe():
    """recipes/ddpg_filtered.py as a module (its ``train`` is what is timed)."""
    path = ROOT / "recipes" / "ddpg_filtered.py"
    spec = importlib.util.spec_from_file_location("ddpg_filtered_recipe", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def autoencoders():
    return [TiedAutoencoder(AutoencoderConfig()).eval() for _ in range(2)]


def torchrl_pipeline(steps: int, warmup: int, collector: str) -> float:
    """Iterations/s of ddpg_filtered's own loop (collector, buffer, DDPGLoss)."""
    run = Path(tempfile.mkdtemp(prefix="bench_train_"))
    cfg = LearnerConfig(
        total_steps=warmup + steps,
        learning_starts=16,
        checkpoint_every=35 * 10**7,
        wandb=False,
        progress=False,
        run_dir=str(run),
        log_every=10**9,
        n_gp=max(20, warmup // 2 // 5 * 5),  # a multiple of frames_per_batch
        collector=collector,
        # the random gray autoencoders above: the paper's detector, not the colour
        # default (which needs pretrained colour ones and their background floor)
        detector_input="gray",
        detector_center="kde",
        detector_floor=False,
    )
    make_env = TrainEnvMaker(cfg, seed=0, autoencoders=autoencoders())
    env = make_env()
    agent = Agent(cfg, env.action_spec)
    env.close()
    logs = Logs(run, wandb=False)
    marks = {}
    original = agent.update

    def timed_update(batch):
        if agent.n_updates == warmup:
            marks["start"] = time.perf_counter()
        out = original(batch)
        marks["end"] = time.perf_counter()
        return out

    agent.update = timed_update
    load_recipe().train(cfg, make_env, agent, logs, run)
    elapsed = marks["end"] - marks["start"]
    logs.close()
    shutil.rmtree(run, ignore_errors=True)
    return (agent.n_updates - warmup) / elapsed


def bare_loop(steps: int, warmup: int, batch: int = 16) -> float:
    """The same work without TorchRL: simulator calls, tensors, a plain update."""
    sim = StereoHeadSim("train")
    rng = np.random.default_rng(0)
    aes = autoencoders()
    defaults = LearnerConfig()
    gamma = defaults.gamma
    net = NetConfig(batch_norm=defaults.batch_norm)
    critic = FixationCritic(0.1, net)
    actor = FixationActor(
        0.1, net, trunk=critic.trunk if defaults.shared_trunk else None
    )
    target = copy.deepcopy(critic)
    opt_q = torch.optim.Adam(critic.parameters(), 1e-3, fused=True)
    opt_pi = torch.optim.Adam(actor.head.parameters(), 1e-4, fused=True)
    n = warmup + steps
    obs_l, obs_r = torch.zeros(n + 1, 1, 50, 50), torch.zeros(n + 1, 1, 50, 50)
    joints, acts, rews = torch.zeros(n + 1, 3), torch.zeros(n, 3), torch.zeros(n, 1)
    centre = torch.tensor([100.0, 100.0])

    def observe(i):
        left, right = sim.render()
        obs_l[i, 0] = torch.from_numpy(to_gray(left)).float() / 255
        obs_r[i, 0] = torch.from_numpy(to_gray(right)).float() / 255
        joints[i] = torch.as_tensor(sim.joints, dtype=torch.float32)

    sim.place_object(rng)
    observe(0)
    start = None
    for t in range(n):
        if t == warmup:
            start = time.perf_counter()
        actor.eval()
        with torch.no_grad():
            a = actor(obs_l[t : t + 1], obs_r[t : t + 1], joints[t : t + 1])[0]
        a = (a + 0.02 * torch.randn(3)).clamp(-0.1, 0.1)
        sim.apply_action(a.double().numpy())
        observe(t + 1)
        with torch.no_grad():
            reward = 0.0
            for ae, img in zip(aes, (obs_l, obs_r), strict=True):
                err = (img[t + 1] - ae(img[t + 1 : t + 2])[0]).abs()[0]
                reward += fixation_reward(kde_detect(err) * 4, centre, 141.42)
        acts[t], rews[t] = a, reward
        if t + 1 < batch:
            continue
        actor.train()
        critic.train()
        target.train()
        idx = torch.randint(0, t + 1, (batch,))
        s = (obs_l[idx], obs_r[idx], joints[idx])
        s2 = (obs_l[idx + 1], obs_r[idx + 1], joints[idx + 1])
        with torch.no_grad():
            y = rews[idx] + gamma * target(*s2, actor(*s2))  # eq. 3
        loss_q = 0.5 * (critic(*s, acts[idx]) - y).pow(2).mean()
        opt_q.zero_grad()
        loss_q.backward()
        opt_q.step()
        loss_pi = -critic(*s, actor(*s)).mean()  # eq. 4
        opt_pi.zero_grad()
        loss_pi.backward()
        opt_pi.step()
        if t % 100 == 0:
            target.load_state_dict(critic.state_dict())
    sim.close()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    runs = {"torchrl_async": [], "torchrl_sync": [], "bare": []}
    for _ in range(args.repeats):
        runs["torchrl_async"].append(torchrl_pipeline(args.steps, args.warmup, "async"))
        runs["torchrl_sync"].append(torchrl_pipeline(args.steps, args.warmup, "sync"))
        runs["bare"].append(bare_loop(args.steps, args.warmup))
    med = {k: float(np.median(v)) for k, v in runs.items()}
    out = {
        "torchrl_async_iter_per_s": med["torchrl_async"],
        "torchrl_sync_iter_per_s": med["torchrl_sync"],
        "bare_iter_per_s": med["bare"],
        "ratio": med["torchrl_sync"] / med["bare"],
        "async_speedup": med["torchrl_async"] / med["torchrl_sync"],
        "runs": runs,
        "steps": args.steps,
        "threads": args.threads,
        "minutes_for_150k": 150_000 / med["torchrl_async"] / 60,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()

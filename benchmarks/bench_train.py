"""Training iterations/s: the recipe (TorchRL) vs a bare PyTorch loop of the same work.

One iteration = one env step at 200 x 200 (two renders, the truth projections) + the
default reward stack (colour autoencoders, background floor, KDE + blob detection,
eqs. 7-8, the vergence term, Delta Det) + Algorithm 1's filter decision and uint8
storage + one DDPG update at N_b = 32 (16 before 0.3.0), with an episode reset every
N_eps = 35 steps.
The filtered case with the defaults of ``LearnerConfig`` (and its pretrained
autoencoders, trained first if none are cached). Loops, side by side, alternating:

- ``recipe_async``: ``recipes/ddpg_filtered.py``'s own ``train`` with its default
  ``AsyncCollector`` (env + reward transforms in a worker, updates here);
- ``recipe_sync``: the same loop with the single-process ``Collector``;
- ``bare``: one process, no TorchRL and no tensordict: ``StereoHeadSim``, the same
  detector methods (``AnomalyDetection.error_maps`` / ``locate``), reward functions
  and GP decision (``GPOutlierFilter.decide``), tensor ring buffers of uint8 images,
  the same networks and a hand-written update of the same losses and fused Adam;
- ``recipe_sync_adaptive`` (with ``--adaptive``): ``recipe_sync`` with the adaptive
  background (``--adapt-background``, its defaults, and ``--adapt KEY=VALUE``
  overrides such as ``adapt_floor_rate=0.05``); ``adaptive_cost`` = recipe_sync /
  recipe_sync_adaptive - 1, the share of training time the adaptation adds;
  ``recipe_sync_adaptive_baseline`` (with ``--adapt-baseline KEY=VALUE``): the same
  with other adaptive options on top, side by side (``adaptive_cost_baseline``);
  ``adaptation_share``: per adaptive loop, the median share of its timed wall time
  spent inside the adaptation's calls, measured within each run and so robust to
  the machine's speed from run to run (in line: all of its work; overlapped: the
  caller's part only, not the round's thread nor what that thread slows);
- ``baseline_async`` / ``baseline_sync`` (with ``--baseline-root DIR``): the recipe
  of another checkout (e.g. ``git worktree add /tmp/base <commit>``), run in a
  subprocess that imports that checkout's ``fixrl``;
- ``case_sync`` / ``case_async`` (with ``--case NAME``): the recipe with a case of
  the sweep (``fixrl.experiments.cases``, e.g. ``lever_combined``) in place of the
  defaults, inside the same window (its learning starts, random steps and budget
  are the bench's); ``case_speed_async`` = case_async / recipe_async (>= 1: no
  slower than the default), and with ``--baseline-root`` ``case_speedup_async`` =
  case_async / baseline_async (the case against the other checkout).

``ratio`` = recipe_sync / bare, both serial (TorchRL's assembly cost: >= 1 means no
cost); ``speedup`` = recipe_async / baseline_async. Medians over ``--repeats``.
Timing starts at the 100th update, after the GP fit (N_gp = learning_starts here).

    python benchmarks/bench_train.py [--steps 1500] [--repeats 3] \
        [--baseline-root /tmp/base] [--out docs/results/bench_train.json]
    python benchmarks/bench_train.py --case lever_combined --case-only \
        --out docs/results/bench_train_lever_combined.json
    python benchmarks/bench_train.py --adaptive --adaptive-only \
        --adapt adapt_every=50 adapt_updates=4 adapt_lr=1e-3 adapt_floor_rate=0.05 \
        adapt_trim=0.05 adapt_overlap=true --adapt-baseline adapt_overlap=false
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
WARMUP_UPDATES = 100
CHILD = "--child"
"""First argument of a child process (``recipe_rate_in``): ``--child ROOT COLLECTOR
STEPS [OVERRIDES]``, read by position (OVERRIDES: a JSON dict of learner options):
that process imports ROOT's own ``fixrl``, which may predate ``fixrl.cli``."""

if sys.argv[1:2] != [CHILD]:
    from fixrl.cli import parse, usage_error
    from fixrl.options import PositiveInt


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_train.py``."""

    steps: PositiveInt = 1500
    """Timed iterations of each loop (after the GP fit and the warm-up updates)."""
    repeats: PositiveInt = 3
    """Runs of each loop, alternating (medians)."""
    baseline_root: str | None = None
    """Another checkout whose recipe is the baseline."""
    out: str | None = None
    """Write the JSON result here too."""
    adaptive: bool = False
    """Also time the sync loop with the adaptive background (``adaptive_cost``)."""
    adapt: tuple[str, ...] = ()
    """The adaptive loop's learner options beside --adapt-background, KEY=VALUE."""
    adaptive_only: bool = False
    """With --adaptive: time recipe_sync and recipe_sync_adaptive only (the cost is
    their ratio)."""
    adapt_baseline: tuple[str, ...] = ()
    """With --adaptive: a second adaptive loop beside it, --adapt with these
    KEY=VALUE options on top (e.g. adapt_overlap=false: the rounds in line), and
    its cost (``adaptive_cost_baseline``)."""
    case: str | None = None
    """Also time this case of the sweep (``fixrl.experiments.cases``) beside the
    default, sync and async (``case_speed_async``)."""
    case_only: bool = False
    """With --case: time recipe_sync / recipe_async and the case's loops only."""


def bench_window(collector: str, steps: int, run_dir: str) -> dict:
    """The learner options that make the bench's window: the GP fitted when the
    updates begin at step 500, no random steps, nothing logged or checkpointed."""
    return dict(
        total_steps=500 + WARMUP_UPDATES + steps,
        learning_starts=500,
        random_steps=0,
        n_gp=500,
        checkpoint_every=35 * 10**7,
        log_every=10**9,
        wandb=False,
        progress=False,
        collector=collector,
        run_dir=run_dir,
    )


def bench_config(collector: str, steps: int, run_dir: str, **overrides):
    """The default filtered learner, shortened: GP fitted when updates begin."""
    from fixrl.config.learner import learner_config

    return learner_config(**bench_window(collector, steps, run_dir), **overrides)


def case_overrides(name: str) -> dict:
    """A case's learner options that differ from the defaults, less the bench's
    window (``bench_window``): the same loop and window, the case's learner."""
    from fixrl.config.learner import LearnerConfig, parse_learner_args
    from fixrl.experiments.cases import CASES

    if name not in CASES:
        usage_error(Options, f"--case {name!r} is not a case; known: {sorted(CASES)}")
    cfg, default = parse_learner_args(list(CASES[name])), LearnerConfig()
    window = bench_window("sync", 1, "")
    return {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(LearnerConfig)
        if f.name not in window and getattr(cfg, f.name) != getattr(default, f.name)
    }


def recipe_rate(
    root: str, collector: str, steps: int, overrides: dict | None = None
) -> tuple[float, float, float]:
    """Iterations/s of ``root``'s recipe loop (``train``) from the 100th update, the
    mean time of one update (ms) inside it, and the share of that wall time spent in
    the adaptive background's calls (0 without one; with ``adapt_overlap`` the
    caller's part only, not the round's thread)."""
    from fixrl.ddpg.agent import Agent
    from fixrl.training.logs import Logs
    from fixrl.training.reward_env import TrainEnvMaker, autoencoders_of, build_env

    path = Path(root) / "recipes" / "ddpg_filtered.py"
    spec = importlib.util.spec_from_file_location("bench_recipe", path)
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    run = Path(tempfile.mkdtemp(prefix="bench_train_"))
    cfg = bench_config(collector, steps, str(run), **(overrides or {}))
    torch.set_num_threads(cfg.threads)
    env = build_env(cfg, object_set="train", seed=0, training=True)
    make_env = TrainEnvMaker(cfg, seed=0, autoencoders=autoencoders_of(env))
    agent = Agent(cfg, env.action_spec)
    env.close()
    logs = Logs(run, wandb=False)
    marks = {"in_updates": 0.0}
    update = agent.update

    def timed_update(batch):
        begin = time.perf_counter()
        if agent.n_updates == WARMUP_UPDATES:
            marks["start"] = begin
        out = update(batch)
        marks["end"] = time.perf_counter()
        if agent.n_updates > WARMUP_UPDATES:
            marks["in_updates"] += marks["end"] - begin
        return out

    agent.update = timed_update
    marks["in_adaptation"] = 0.0
    adaptation = getattr(recipe, "BackgroundAdaptation", None)  # older roots: none
    if adaptation is not None:

        class TimedAdaptation(adaptation):
            def __call__(self, batch):
                begin = time.perf_counter()
                out = super().__call__(batch)
                if "start" in marks:  # inside the timed window
                    marks["in_adaptation"] += time.perf_counter() - begin
                return out

        recipe.BackgroundAdaptation = TimedAdaptation
    recipe.train(cfg, make_env, agent, logs, run)
    logs.close()
    shutil.rmtree(run, ignore_errors=True)
    timed = agent.n_updates - WARMUP_UPDATES
    wall = marks["end"] - marks["start"]
    share = marks["in_adaptation"] / wall
    return timed / wall, 1e3 * marks["in_updates"] / timed, share


def recipe_rate_in(
    root: str, collector: str, steps: int, overrides: dict | None = None
) -> tuple[float, float, float]:
    """``recipe_rate`` in a fresh process that imports ``root``'s own ``fixrl``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, str(Path(__file__).resolve()), CHILD, str(root)]
    cmd += [collector, str(steps)] + ([json.dumps(overrides)] if overrides else [])
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    rate, update_ms, share = json.loads(out.stdout.strip().splitlines()[-1])
    return rate, update_ms, share


def bare_loop(steps: int) -> tuple[float, float, float]:
    """The same work as ``recipe_sync`` without TorchRL or tensordict: iterations/s
    and the mean update time (ms)."""
    from fixrl.envs.simulator import StereoHeadSim
    from fixrl.models.actor_critic import FixationActor, FixationCritic, NetConfig
    from fixrl.pretrain import load_background, load_or_pretrain_autoencoders
    from fixrl.training.reward_env import autoencoder_variant, make_gp_filter
    from fixrl.transforms import AnomalyDetection
    from fixrl.transforms.detection_change import CAMERA_JOINTS
    from fixrl.transforms.grayscale import to_small_batch
    from fixrl.transforms.reward import fixation_reward

    cfg = bench_config("sync", steps, "")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(0)
    sim = StereoHeadSim("train")  # the default HeadConfig: 200 x 200, 0.1 rad
    rng = np.random.default_rng(0)
    scene = sim.scene_hash()
    variant = autoencoder_variant(cfg)  # the run's input and occluders
    aes = load_or_pretrain_autoencoders(
        scene, cfg.image_size, **variant, progress=False
    )
    floor = load_background(scene, **variant)
    detector = AnomalyDetection(aes, center=cfg.detector_center, background=floor)
    gp = make_gp_filter(cfg)
    net = NetConfig(batch_norm=cfg.batch_norm)
    layout = dict(memory_format=torch.channels_last)
    critic = FixationCritic(cfg.max_step_rad, net).to(**layout)
    actor = FixationActor(cfg.max_step_rad, net, trunk=critic.trunk).to(**layout)
    target_head = copy.deepcopy(critic.head)  # Q_T's head on the online trunk
    opt_q = torch.optim.Adam(critic.parameters(), cfg.critic_lr, fused=True)
    opt_pi = torch.optim.Adam(actor.head.parameters(), cfg.actor_lr, fused=True)
    # T_buf: uint8 images, as the recipe's QuantizeGray stores them
    cap, g = cfg.buffer_size, cfg.image_size // 4
    buf = {
        "img": torch.zeros(cap, 2, 1, g, g, dtype=torch.uint8),
        "next_img": torch.zeros(cap, 2, 1, g, g, dtype=torch.uint8),
        "q": torch.zeros(cap, 3),
        "next_q": torch.zeros(cap, 3),
        "a": torch.zeros(cap, 3),
        "r": torch.zeros(cap, 1),
        "term": torch.zeros(cap, 1),
    }
    n_stored, centre, d_max = 0, torch.tensor([100.0, 100.0]), 200 / 2**0.5
    cams = [list(j) for j in CAMERA_JOINTS]

    def observe():
        left, right = sim.render()
        sim.projections_px()  # the env's truth keys, every step
        pixels = np.stack([left, right])
        gray = torch.from_numpy(to_small_batch(pixels, g, "gray"))
        colour = torch.from_numpy(to_small_batch(pixels, g, cfg.detector_input))
        q = torch.as_tensor(sim.joints, dtype=torch.float32)
        error = detector.error_maps(list(colour.float().div_(255)), q)
        return gray, q, detector.locate(error)

    def reset():
        sim.place_object(rng)
        sim.set_joints(np.asarray(sim.config.initial_joints, dtype=float))
        return observe()

    def update(idx):
        img, nimg = buf["img"][idx].float() / 255, buf["next_img"][idx].float() / 255
        q, nq, a = buf["q"][idx], buf["next_q"][idx], buf["a"][idx]
        with torch.no_grad():  # eq. 3
            f2 = critic.trunk(nimg[:, 0], nimg[:, 1])
            a2 = actor.act(f2, nq)
            y = buf["r"][idx] + cfg.gamma * (1 - buf["term"][idx]) * target_head(
                critic.head_input(f2, nq, a2)
            )
        f = critic.trunk(img[:, 0], img[:, 1])
        loss_q = (critic.value(f, q, a) - y).pow(2).mean()
        pi = actor.act(f.detach(), q)
        frozen = {n: p.detach() for n, p in critic.head.named_parameters()}
        q_pi = torch.func.functional_call(
            critic.head, frozen, (critic.head_input(f.detach(), q, pi),)
        )
        loss_pi = -q_pi.mean()  # eq. 4
        opt_q.zero_grad(set_to_none=True)
        opt_pi.zero_grad(set_to_none=True)
        (loss_q + loss_pi).backward()
        opt_q.step()
        opt_pi.step()

    gray, q, det = reset()
    t_ep, n_updates, start, round_, in_updates = 0, 0, None, [], 0.0
    for _ in range(cfg.total_steps):
        actor.eval()
        with torch.no_grad():
            a = actor(*(gray[None].float() / 255).unbind(1), q[None])[0]
        a = (a + cfg.exploration_std * torch.randn(3)).clamp(
            -cfg.max_step_rad, cfg.max_step_rad
        )
        sim.apply_action(a.double().numpy())
        t_ep += 1
        gray2, q2, det2 = observe()
        r = fixation_reward(det2, centre, d_max).sum(0)
        vergence = q2[0] - q2[1]
        r = r - 0.5 * float(not 0.0 <= vergence <= np.radians(20.0))
        change = torch.linalg.vector_norm(det2 - det, dim=-1)
        step = torch.stack([torch.linalg.vector_norm((q2 - q)[j]) for j in cams])
        round_.append((gray, q, a, r, gray2, q2, change, step))
        if t_ep == cfg.episode_steps:
            (gray, q, det), t_ep = reset(), 0
        else:
            gray, q, det = gray2, q2, det2
        if len(round_) < cfg.frames_per_batch:
            continue
        # line 3, then lines 11-13 and 16: keep the inliers, fit the GP when due
        changes = torch.stack([x[6] for x in round_])
        keep = gp.decide(torch.stack([x[7] for x in round_]), changes)
        for x, k in zip(round_, keep.tolist(), strict=True):
            if k:
                i = n_stored % cap
                buf["img"][i], buf["q"][i], buf["a"][i], buf["r"][i] = x[0], *x[1:4]
                buf["next_img"][i], buf["next_q"][i] = x[4], x[5]
                n_stored += 1
        if gp.fit_due:
            gp.fit()
        n, round_ = len(keep), []
        if n_stored < cfg.learning_starts:
            continue
        critic.train()
        actor.train()
        idx = torch.randint(0, min(n_stored, cap), (n, cfg.batch_size))
        for i in idx:  # lines 14-15: one update per env step
            begin = time.perf_counter()
            if n_updates == WARMUP_UPDATES:
                start = begin
            update(i)
            n_updates += 1
            if n_updates > WARMUP_UPDATES:
                in_updates += time.perf_counter() - begin
            if n_updates % cfg.target_update_every == 0:
                target_head.load_state_dict(critic.head.state_dict())
    elapsed = time.perf_counter() - start
    sim.close()
    timed = n_updates - WARMUP_UPDATES
    return timed / elapsed, 1e3 * in_updates / timed, 0.0


def main() -> None:
    args = parse(Options, description=__doc__.splitlines()[0])
    if (args.adaptive_only or args.adapt_baseline) and not args.adaptive:
        usage_error(Options, "--adaptive-only and --adapt-baseline need --adaptive")
    if args.case_only and not args.case:
        usage_error(Options, "--case-only needs --case NAME")
    if args.case_only and args.adaptive_only:
        usage_error(Options, "--case-only and --adaptive-only exclude each other")
    case = case_overrides(args.case) if args.case else None
    if args.baseline_root and not (Path(args.baseline_root) / "recipes").is_dir():
        usage_error(
            Options, f"--baseline-root {args.baseline_root} has no recipes/ folder"
        )
    # serial loops first, then the asynchronous ones, baseline beside each
    loops = {"recipe_sync": lambda: recipe_rate_in(str(ROOT), "sync", args.steps)}
    if args.adaptive:
        adapt = {"adapt_background": True, **adapt_overrides(args.adapt)}
        loops["recipe_sync_adaptive"] = lambda: recipe_rate_in(
            str(ROOT), "sync", args.steps, adapt
        )
        if args.adapt_baseline:
            adapt_base = {**adapt, **adapt_overrides(args.adapt_baseline)}
            loops["recipe_sync_adaptive_baseline"] = lambda: recipe_rate_in(
                str(ROOT), "sync", args.steps, adapt_base
            )
    if args.baseline_root:
        base = args.baseline_root
        loops["baseline_sync"] = lambda: recipe_rate_in(base, "sync", args.steps)
    if case is not None:
        loops["case_sync"] = lambda: recipe_rate_in(str(ROOT), "sync", args.steps, case)
    loops["bare"] = lambda: bare_loop(args.steps)
    loops["recipe_async"] = lambda: recipe_rate_in(str(ROOT), "async", args.steps)
    if args.baseline_root:
        loops["baseline_async"] = lambda: recipe_rate_in(base, "async", args.steps)
    if case is not None:
        loops["case_async"] = lambda: recipe_rate_in(
            str(ROOT), "async", args.steps, case
        )
    if args.adaptive_only:
        loops = {k: v for k, v in loops.items() if k.startswith("recipe_sync")}
    if args.case_only:
        keep = ("recipe_sync", "recipe_async", "case_sync", "case_async")
        loops = {k: v for k, v in loops.items() if k in keep}
    runs = {name: [] for name in loops}
    update_ms = {name: [] for name in loops}
    shares = {name: [] for name in loops}
    for _ in range(args.repeats):
        for name, loop in loops.items():
            rate, ms, share = loop()
            runs[name].append(rate)
            update_ms[name].append(ms)
            shares[name].append(share)
            print(f"{name} {rate:.1f} it/s, update {ms:.1f} ms", file=sys.stderr)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    out = {f"{k}_iter_per_s": v for k, v in med.items()}
    out["update_ms"] = {k: float(np.median(v)) for k, v in update_ms.items()}
    if "bare" in med:
        out["ratio_sync_vs_bare"] = med["recipe_sync"] / med["bare"]
    if args.adaptive:
        out["adaptive_cost"] = med["recipe_sync"] / med["recipe_sync_adaptive"] - 1
        out["adaptive_options"] = adapt
        if args.adapt_baseline:
            base_rate = med["recipe_sync_adaptive_baseline"]
            out["adaptive_cost_baseline"] = med["recipe_sync"] / base_rate - 1
            out["adaptive_baseline_options"] = adapt_base
        # within each run, robust to the machine's speed between runs: the loop's
        # time in the adaptation's calls (in line: all of it; overlapped: the
        # caller's part, without the round's thread and what it slows)
        out["adaptation_share"] = {
            k: float(np.median(v)) for k, v in shares.items() if "adaptive" in k
        }
        out["adaptation_shares"] = {k: v for k, v in shares.items() if "adaptive" in k}
    if case is not None:
        out["case"] = {"name": args.case, "options": case}
        out["case_speed_sync"] = med["case_sync"] / med["recipe_sync"]
        out["case_speed_async"] = med["case_async"] / med["recipe_async"]
        if "baseline_async" in med:  # the case against the other checkout
            out["case_speedup_async"] = med["case_async"] / med["baseline_async"]
            out["case_speedup_sync"] = med["case_sync"] / med["baseline_sync"]
    if args.baseline_root and not (args.adaptive_only or args.case_only):
        out["speedup_async"] = med["recipe_async"] / med["baseline_async"]
        out["speedup_sync"] = med["recipe_sync"] / med["baseline_sync"]
        out["baseline_root"] = args.baseline_root
    out.update(
        runs=runs,
        steps=args.steps,
        repeats=args.repeats,
        minutes_for_150k=150_000 / med.get("recipe_async", med["recipe_sync"]) / 60,
        machine=f"{os.cpu_count()} CPU cores, torch {torch.__version__}",
    )
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


def adapt_overrides(words: tuple[str, ...]) -> dict:
    """``--adapt`` KEY=VALUE words as learner options, read by the learner's own
    parser (so that ``adapt_overlap=false`` is False)."""
    from fixrl.config.learner import LearnerConfig, parse_learner_args

    fields = {
        f.name: f
        for f in dataclasses.fields(LearnerConfig)
        if f.name.startswith("adapt_") and f.name != "adapt_background"
    }
    out = {}
    for word in words:
        key, sep, value = word.partition("=")
        if not sep or key not in fields:
            usage_error(
                Options,
                f"--adapt {word!r} must be KEY=VALUE with KEY one of {sorted(fields)}",
            )
        cfg = parse_learner_args([f"--{key.replace('_', '-')}", value])
        out[key] = getattr(cfg, key)
    return out


if __name__ == "__main__":
    if sys.argv[1:2] == [CHILD]:  # one recipe_rate in this process
        root, collector, steps, *extra = sys.argv[2:]
        overrides = json.loads(extra[0]) if extra else None
        print(json.dumps(recipe_rate(root, collector, int(steps), overrides)))
    else:
        main()

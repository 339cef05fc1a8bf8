"""The noise ablation as a sweep: its options, its plan and its launch.

Each (case, seed) is one run of the learner recipe in its own folder
``<sweep_dir>/<case>_s<seed>``, launched as a subprocess (a crash fails that run
only; its output goes to ``train.log`` there). ``plan`` decides per run folder
whether it is finished (skipped), resumes from its checkpoint or starts; a folder
run with other options is refused.
"""

from __future__ import annotations

import json
import shlex
import shutil
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

from fixrl.cli import build_config, dataclass_parser
from fixrl.config.learner import (
    EVAL_OPTIONS,
    RUNTIME_OPTIONS,
    parse_learner_args,
    resolved_values,
)
from fixrl.config.learner import PRESETS as LEARNER_PRESETS
from fixrl.experiments.cases import CASES, IMPULSE_STUDY, LEVER_SCREEN, impulse_name
from fixrl.experiments.sweep import Job, forwarded_env, run_local, run_ray
from fixrl.options import (
    NON_EMPTY,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
    check_fields,
)
from fixrl.training.run_folder import ERRORS_CSV, METRICS_DIR, TRAIN_LOG, RunFolder


@dataclass
class AblationConfig:
    """Options of the sweep; every other option is passed to the learner."""

    cases: Annotated[tuple[str, ...], NON_EMPTY] = ("noisy", "filtered", "supervised")
    """Reward cases: the paper's noisy (r_w), filtered (r_wf), supervised (r_s); beyond
    it: paper_filter (Algorithm 1's literal rule: one Gaussian GP on ||Delta q||; the
    default filtered case uses per-camera inputs and a Student-t fit), trimmed
    (per-camera Gaussian GP refit after dropping flagged rows, twice), huber (filtered +
    smooth-L1 critic loss), median_reward (noisy + a median of each camera's reward
    over the last 3 steps, after [11]), filtered_gray / noisy_gray (the paper's gray
    detector, KDE argmax, no background floor, instead of the default detector),
    paper (the paper's own configuration: that detector, the literal filter,
    BatchNorm, two trunks), and the controlled impulse study impulse<pct>[_run5]_
    <noisy|filtered|twostep> (the exact detection with isolated or 5-step impulses
    at 0, 1.5, 3, 10 or 30 % of each camera's steps,
    ``fixrl.transforms.impulse_noise``; twostep: filtered with the filter's two-step
    test)."""
    seeds: Annotated[tuple[int, ...], NON_EMPTY] = (0, 1, 2)
    """Seeds per case (the paper averages three experiments)."""
    case_seeds: tuple[str, ...] = ()
    """Other seeds for some cases, as case=seed[,seed...], e.g. paper=0: that case
    runs (and is reported) with those seeds only."""
    sweep_dir: str = "runs/ablation_noise"
    """Folder of the run folders <case>_s<seed>."""
    report_dir: str = ""
    """Report folder; default <sweep_dir>/report."""
    learner_preset: str = ""
    """Preset of the learner for every run ('quick', 'tiny'; empty: the paper's)."""
    total_steps: NonNegativeInt = 0
    """N_tot per run (0: the learner's or its preset's)."""
    eval_episodes: NonNegativeInt = 0
    """Evaluation episodes per object set and run (0: the learner's or its preset's)."""
    learner_args: str = ""
    """More learner options as one string, e.g. '--batch-size 32'; options this
    command does not know are appended here."""
    threads: PositiveInt = 1
    """torch threads (and Ray CPUs) per run."""
    workers: PositiveInt = 1
    """Local runs at a time (without --ray-address)."""
    ray_address: str = ""
    """Dispatch runs as Ray tasks: a cluster address ('auto', 'ray://host:10001') or
    'local' to start a local Ray; empty: local processes."""
    report_only: bool = False
    """Run nothing; aggregate the finished runs."""
    export_dir: str = ""
    """Also copy each finished run's report inputs and logs (not its checkpoint) into
    <export_dir>/<case>_s<seed>, e.g. docs/results/table2; then --report-only
    --sweep-dir <export_dir> makes the same report from the copy."""
    smoothing: Annotated[float, Range(0, 1, low_open=True)] = 0.01
    """alpha of the exponential smoothing of the Fig. 8 curves."""
    reach_px: PositiveFloat = 10.0
    """Threshold of the 'steps to reach e_p <= x px' learning-speed figure."""
    oracle_placements: NonNegativeInt = 2000
    """Placements per object set for the geometric oracle floor (0: skip)."""


PRESETS = {
    "quick": {"learner_preset": "quick"},
    # the controlled impulse study at about a third of N_tot, so that its 19 runs fit
    # in a few days on 2 cores; 52,500 = 5 checkpoints of 10,500 steps
    "impulse": {
        "cases": IMPULSE_STUDY,
        "seeds": (0,),
        # three seeds at the paper's rate (3 % of the samples), where the difference
        # between the rules is smallest and one seed cannot tell it from the spread
        "case_seeds": tuple(
            f"{impulse_name(rule, 0.015)}=0,1,2" for rule in ("noisy", "filtered")
        ),
        "total_steps": 52_500,
        "eval_episodes": 500,
        "oracle_placements": 0,
        "learner_args": "--video-episodes 0",
    },
    # beyond the paper: the learner's levers screened on a reduced budget, one seed,
    # the greedy curve (20 episodes) every 2500 steps to read the learning speed
    "levers": {
        "cases": LEVER_SCREEN,
        "seeds": (0,),
        "total_steps": 20_000,
        "eval_episodes": 200,
        "oracle_placements": 0,
        "learner_args": "--video-episodes 0 --greedy-eval-every 2500 "
        "--greedy-eval-episodes 20 --checkpoint-every 5250 --eval-sets train test eval",
    },
    "tiny": {
        "cases": ("noisy", "filtered"),
        "seeds": (0,),
        "learner_preset": "tiny",
        "total_steps": 175,
        "eval_episodes": 2,
        "oracle_placements": 20,
        "learner_args": "--video-episodes 0 --wandb false",
    },
}


@dataclass(frozen=True)
class Run:
    """One (case, seed): its folder, learner options and what to do with it."""

    case: str
    seed: int
    run_dir: Path
    argv: tuple[str, ...]
    action: str  # "done" (skip), "resume" or "new"


def learner_argv(cfg: AblationConfig, case: str, seed: int, run_dir: Path) -> list[str]:
    """The learner's command-line options for one run (case options last: they win)."""
    argv = ["--preset", cfg.learner_preset] if cfg.learner_preset else []
    if cfg.total_steps:
        argv += ["--total-steps", str(cfg.total_steps)]
    if cfg.eval_episodes:
        argv += ["--eval-episodes", str(cfg.eval_episodes)]
    argv += shlex.split(cfg.learner_args)
    return [
        *argv,
        "--seed",
        str(seed),
        "--run-dir",
        str(run_dir),
        "--threads",
        str(cfg.threads),
        "--progress",
        "false",
        *CASES[case],
    ]


def run_action(run_dir: Path, expected: dict) -> str:
    """'done', 'resume' or 'new' for a run folder; refuses one with other options."""
    run = RunFolder(run_dir)
    if not run.config.exists():
        return "new"
    # an older release's run: the options it ran with; Nones that stand for another
    # option's value filled in on both sides (a run with them spelled out is the same)
    saved, expected = resolved_values(run.read_config()), resolved_values(expected)
    changed = {
        k for k in expected if k not in RUNTIME_OPTIONS and saved.get(k) != expected[k]
    }
    diff = ", ".join(
        f"{k}: {saved.get(k)!r} -> {expected[k]!r}" for k in sorted(changed)
    )
    if changed - EVAL_OPTIONS:
        raise ValueError(
            f"{run_dir} was run with other options ({diff}); use another "
            "--sweep-dir or delete that run folder"
        )
    if run.finished() and not changed:
        return "done"
    if run.has_checkpoint():
        return "resume"  # also re-evaluates a finished run whose evaluation changed
    if run.finished():  # an exported copy: "new" would retrain it in place
        raise ValueError(
            f"{run_dir} is a finished run without its checkpoint (an exported copy) "
            f"and its evaluation differs ({diff}): it cannot be re-evaluated; run "
            "the sweep with the options it was evaluated with, or use another "
            "--sweep-dir"
        )
    return "new"


def clear_partial(run_dir: Path) -> None:
    """A run killed before its first checkpoint restarts: drop its appended logs."""
    (run_dir / ERRORS_CSV).unlink(missing_ok=True)
    shutil.rmtree(run_dir / METRICS_DIR, ignore_errors=True)


def case_seed_map(cfg: AblationConfig) -> dict[str, tuple[int, ...]]:
    """``--case-seeds`` as {case: seeds}; a malformed entry names the form."""
    out = {}
    for entry in cfg.case_seeds:
        name, sep, seeds = entry.partition("=")
        try:
            values = tuple(int(x) for x in seeds.split(",")) if sep else ()
        except ValueError:
            values = ()
        if name not in cfg.cases or not values or len(set(values)) != len(values):
            raise ValueError(
                f"--case-seeds entry {entry!r} must be case=seed[,seed...] with a case "
                f"of --cases {list(cfg.cases)} and distinct integer seeds, e.g. paper=0"
            )
        out[name] = values
    return out


def seeds_of(cfg: AblationConfig, case: str) -> tuple[int, ...]:
    """The seeds of ``case``: its ``--case-seeds`` entry, else ``--seeds``."""
    return case_seed_map(cfg).get(case, cfg.seeds)


def plan(cfg: AblationConfig) -> list[Run]:
    """Every (case, seed) of the sweep, with its learner options and action."""
    runs = []
    for case in cfg.cases:
        for seed in seeds_of(cfg, case):
            # absolute, links kept: a linked run (a committed copy, another case's
            # run) keeps its <case>_s<seed> name in the report and the export
            run_dir = Path(cfg.sweep_dir).absolute() / f"{case}_s{seed}"
            argv = learner_argv(cfg, case, seed, run_dir)
            learner = parse_learner_args(argv)  # bad learner options fail here
            expected = json.loads(json.dumps(asdict(learner)))
            if cfg.report_only:  # aggregate what is there, whatever it ran with
                action = "done" if RunFolder(run_dir).finished() else "new"
            else:
                action = run_action(run_dir, expected)
            runs.append(Run(case, seed, run_dir, tuple(argv), action))
    return runs


def launch(cfg: AblationConfig, runs: list[Run], learner: Path) -> list[dict]:
    """Run the unfinished runs of the ``learner`` recipe locally or on Ray; one
    result per launched run."""
    env = forwarded_env(cfg.threads)
    jobs = []
    for run in runs:
        if run.action == "done":
            continue
        run.run_dir.mkdir(parents=True, exist_ok=True)
        if run.action == "new":
            clear_partial(run.run_dir)
        resume = ("--resume", "true") if run.action == "resume" else ()
        jobs.append(
            Job(
                name=run.run_dir.name,
                cwd=str(Path.cwd()),
                env=env,
                command=(sys.executable, str(learner), *run.argv, *resume),
                log=str(run.run_dir / TRAIN_LOG),
            )
        )
    if not jobs:
        return []

    def report(result: dict) -> None:
        status = "ok" if result["returncode"] == 0 else f"FAILED ({result})"
        print(
            f"[ablation] {result['name']}: {status}, "
            f"{result.get('seconds', 0):.0f} s on {result.get('host', '?')}"
        )

    print(f"[ablation] launching {len(jobs)} run(s): {', '.join(j.name for j in jobs)}")
    if cfg.ray_address:
        return run_ray(
            jobs,
            cfg.ray_address,
            cfg.threads,
            local_cpus=cfg.workers * cfg.threads,
            on_done=report,
        )
    return run_local(jobs, cfg.workers, on_done=report)


def validate(cfg: AblationConfig) -> None:
    """A ``ValueError`` naming the option, the value and the fix, before any run."""
    check_fields(cfg)
    if cfg.learner_preset and cfg.learner_preset not in LEARNER_PRESETS:
        raise ValueError(
            f"learner_preset must be '' or one of {sorted(LEARNER_PRESETS)}, got "
            f"{cfg.learner_preset!r} (--learner-preset)"
        )
    if any(seed < 0 for seed in cfg.seeds):
        raise ValueError(f"seeds must be >= 0, got {cfg.seeds} (--seeds)")
    unknown = [c for c in cfg.cases if c not in CASES]
    if unknown or not cfg.cases:
        raise ValueError(
            f"unknown cases {unknown or '(none given)'}; choose from {list(CASES)}"
        )
    if not cfg.seeds or len(set(cfg.seeds)) != len(cfg.seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {cfg.seeds}")
    case_seed_map(cfg)  # a malformed --case-seeds entry fails here


def parse_args(
    argv: list[str] | None = None, description: str | None = None
) -> AblationConfig:
    """An ``AblationConfig`` from a command line, validated; the options it does not
    know are the learner's, appended to ``learner_args``."""
    parser = dataclass_parser(
        AblationConfig,
        PRESETS,
        description=description,
        preset_help="'quick' (the learner's quick preset), 'impulse' (the controlled "
        "impulse study, 52,500 steps, seed 0; seeds 0-2 at 1.5 %%), 'levers' (the "
        "learner's levers screened, 20,000 steps, seed 0), 'tiny' (tests)",
    )
    known, rest = parser.parse_known_args(argv)
    values = vars(known)
    if rest:  # the learner's own options, e.g. --batch-size 32, after the preset's
        preset = PRESETS.get(values.get("preset"), {}).get("learner_args", "")
        given = values.get("learner_args", preset)
        values["learner_args"] = f"{given} {shlex.join(rest)}"
    preset = PRESETS.get(values.get("preset"), {})
    if "cases" in values and "case_seeds" in preset and "case_seeds" not in values:
        # a preset's seeds for its own cases follow an explicit subset of --cases
        values["case_seeds"] = tuple(
            entry
            for entry in preset["case_seeds"]
            if entry.partition("=")[0] in values["cases"]
        )
    cfg = build_config(AblationConfig, values, PRESETS)
    validate(cfg)
    return cfg

"""The paper's reward-noise comparison (SIII-C, SIII-D: Fig. 8, Table II, Fig. 9).

    python recipes/ablation_noise.py                     # 3 cases x 3 seeds, the paper
    python recipes/ablation_noise.py --preset quick      # reduced budget (stated)
    python recipes/ablation_noise.py --cases filtered paper_filter trimmed huber
    python recipes/ablation_noise.py --workers 2         # two local runs at a time
    python recipes/ablation_noise.py --ray-address auto  # Ray tasks on a cluster
    python recipes/ablation_noise.py --report-only       # aggregate what is there
    python recipes/ablation_noise.py --total-steps 20000 --batch-size 32
                                    # any other learner option is passed through

Each (case, seed) is one run of ``recipes/ddpg_filtered.py`` in its own folder
``<sweep_dir>/<case>_s<seed>``, launched as a subprocess (a crash fails that run
only; its output goes to ``train.log`` there). Rerunning the same command skips the
finished runs (evaluation present, same options) and resumes the unfinished ones
from their checkpoint. The report (``fixrl.experiments.report``) reads only
the run folders, wherever the runs ran.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from fixrl.cli import build_config, dataclass_parser
from fixrl.config.learner import (
    EVAL_OPTIONS,
    RUNTIME_OPTIONS,
    LearnerConfig,
    parse_learner_args,
)
from fixrl.config.learner import PRESETS as LEARNER_PRESETS
from fixrl.experiments.impulse_report import write_impulse_report
from fixrl.experiments.report import export_run, write_report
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

LEARNER = Path(__file__).resolve().parent / "ddpg_filtered.py"
# the paper's detector (SII-C1a): gray input, refined KDE argmax, no background floor
PAPER_DETECTOR = (
    "--detector-input",
    "gray",
    "--detector-center",
    "kde",
    "--detector-floor",
    "false",
)
# case -> learner options; the first three are the paper's r_w, r_wf and r_s
CASES = {
    "noisy": ("--reward", "noisy"),
    "filtered": ("--reward", "filtered"),
    "supervised": ("--reward", "supervised"),
    # the literal rule of Algorithm 1: one Gaussian GP on the whole ||Delta q||
    "paper_filter": (
        "--reward",
        "filtered",
        "--filter-per-camera",
        "false",
        "--gp-likelihood",
        "gaussian",
    ),
    "trimmed": (
        "--reward",
        "filtered",
        "--gp-likelihood",
        "gaussian",
        "--filter-trim",
        "2",
    ),
    "huber": ("--reward", "filtered", "--critic-loss", "smooth_l1"),
    "median_reward": ("--reward", "noisy", "--reward-median-window", "3"),
    # the paper's gray detector (SII-C1a) with the refined KDE argmax, beside the
    # colour default
    "filtered_gray": ("--reward", "filtered", *PAPER_DETECTOR),
    "noisy_gray": ("--reward", "noisy", *PAPER_DETECTOR),
    # the paper's own configuration: its detector, Algorithm 1's literal filter
    # (one Gaussian GP, RBF kernel, on the whole ||Delta q||), BatchNorm, two trunks
    "paper": (
        "--reward",
        "filtered",
        *PAPER_DETECTOR,
        "--filter-per-camera",
        "false",
        "--gp-likelihood",
        "gaussian",
        "--batch-norm",
        "all",
        "--shared-trunk",
        "false",
    ),
}
IMPULSE_RATES = (0.0, 0.015, 0.03, 0.1, 0.3)
"""The controlled impulse study's rates, per camera. A transition's reward is corrupted
when either camera's detection is, 1 - (1 - rate)^2 of them: 1.5 % per camera is the
paper's "about 3 % of the samples" (SII-C3), 3 % per camera about 6 %."""
PERSISTENT_RUN = 5
"""Steps a persistent impulse holds its wrong position."""


IMPULSE_RULES = {
    "noisy": ("noisy", False),
    "filtered": ("filtered", False),
    "twostep": ("filtered", True),
}
"""The study's rules: reward case and the filter's two-step test (beyond the paper)."""


def impulse_case(
    reward: str, rate: float, run_length: int = 1, two_step: bool = False
) -> tuple[str, ...]:
    """Learner options of the controlled study: the exact detection with impulses at
    ``rate`` (isolated, or held ``run_length`` steps), ``reward`` noisy or filtered,
    the filter's two-step test on or off."""
    return (
        "--reward",
        reward,
        "--detection",
        "exact",
        "--impulse-rate",
        str(rate),
        "--impulse-run-length",
        str(run_length),
        "--filter-two-step",
        str(two_step).lower(),
    )


def impulse_name(rule: str, rate: float, run_length: int = 1) -> str:
    """impulse<percent>[_run<L>]_<rule>, e.g. impulse3_noisy, impulse1p5_twostep,
    impulse10_run5_filtered."""
    run_tag = "" if run_length == 1 else f"_run{run_length}"
    percent = f"{rate * 100:g}".replace(".", "p")
    return f"impulse{percent}{run_tag}_{rule}"


for _rate in IMPULSE_RATES:
    for _run in (1, PERSISTENT_RUN) if _rate else (1,):
        for _rule, (_reward, _two_step) in IMPULSE_RULES.items():
            CASES[impulse_name(_rule, _rate, _run)] = impulse_case(
                _reward, _rate, _run, _two_step
            )
IMPULSE_STUDY = (
    *(impulse_name(rule, 0.015) for rule in IMPULSE_RULES),
    impulse_name("noisy", 0.0),
    impulse_name("filtered", 0.0),
    *(impulse_name(rule, rate) for rate in (0.03, 0.1) for rule in IMPULSE_RULES),
    impulse_name("noisy", 0.3),
    impulse_name("filtered", 0.3),
    impulse_name("noisy", 0.1, PERSISTENT_RUN),
    impulse_name("filtered", 0.1, PERSISTENT_RUN),
)
"""The cases of ``--preset impulse`` (15 cases; 19 runs: noisy and filtered at 1.5 %
have seeds 0-2, the others seed 0), the paper's 3 % of the samples first:
isolated impulses at every rate for noisy and filtered, and for the two-step test where
it can differ (at 0 it is the paper's test; at 30 % the fit breaks for both,
``studies/filter_impulses.py``), and persistent ones at 10 %, where the two-step
test cannot help."""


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
    # an option the learner did not have yet when the run started had its default
    saved = {
        **json.loads(json.dumps(dataclasses.asdict(LearnerConfig()))),
        **run.read_config(),
    }
    changed = {
        k for k in expected if k not in RUNTIME_OPTIONS and saved.get(k) != expected[k]
    }
    if changed - EVAL_OPTIONS:
        diff = ", ".join(
            f"{k}: {saved.get(k)!r} -> {expected[k]!r}" for k in sorted(changed)
        )
        raise ValueError(
            f"{run_dir} was run with other options ({diff}); use another "
            "--sweep-dir or delete that run folder"
        )
    if run.finished() and not changed:
        return "done"
    if run.has_checkpoint():
        return "resume"  # also re-evaluates a finished run whose evaluation changed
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
            run_dir = (Path(cfg.sweep_dir) / f"{case}_s{seed}").resolve()
            argv = learner_argv(cfg, case, seed, run_dir)
            learner = parse_learner_args(argv)  # bad learner options fail here
            expected = json.loads(json.dumps(dataclasses.asdict(learner)))
            action = run_action(run_dir, expected)
            runs.append(Run(case, seed, run_dir, tuple(argv), action))
    return runs


def launch(cfg: AblationConfig, runs: list[Run]) -> list[dict]:
    """Run the unfinished runs locally or on Ray; one result per launched run."""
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
                command=(sys.executable, str(LEARNER), *run.argv, *resume),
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


def main(cfg: AblationConfig) -> dict:
    validate(cfg)
    sweep = Path(cfg.sweep_dir)
    sweep.mkdir(parents=True, exist_ok=True)
    print(json.dumps(dataclasses.asdict(cfg), indent=2))
    (sweep / "ablation_config.json").write_text(
        json.dumps(dataclasses.asdict(cfg), indent=2) + "\n"
    )

    # plan: which runs are finished, which resume, which start; then run them
    runs = plan(cfg)
    results = [] if cfg.report_only else launch(cfg, runs)
    failed = [r["name"] for r in results if r["returncode"] != 0]

    # aggregate whatever is finished into the report folder
    report_dir = Path(cfg.report_dir or sweep / "report")
    by_case = {case: [r.run_dir for r in runs if r.case == case] for case in cfg.cases}
    summary = write_report(
        report_dir,
        by_case,
        smoothing=cfg.smoothing,
        reach_px=cfg.reach_px,
        oracle_placements=cfg.oracle_placements,
    )
    study = write_impulse_report(report_dir, [r.run_dir for r in runs])
    if cfg.export_dir:
        for run in runs:
            if (
                RunFolder(run.run_dir).finished()
                and run.run_dir.parent != Path(cfg.export_dir).resolve()
            ):
                export_run(run.run_dir, Path(cfg.export_dir))
    print(
        f"[ablation] report: {report_dir / 'report.md'}"
        + (f" and {report_dir / 'impulse_study.md'}" if study else "")
        + (f"; failed: {', '.join(failed)} (see their train.log)" if failed else "")
    )
    return {
        "launched": [r["name"] for r in results],
        "failed": failed,
        "skipped": [r.run_dir.name for r in runs if r.action == "done"],
        **summary,
    }


def parse_args(argv: list[str] | None = None) -> AblationConfig:
    parser = dataclass_parser(
        AblationConfig,
        PRESETS,
        description=__doc__,
        preset_help="'quick' (the learner's quick preset), 'impulse' (the controlled "
        "impulse study, 52,500 steps, seed 0; seeds 0-2 at 1.5 %%), 'tiny' (tests)",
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
    return build_config(AblationConfig, values, PRESETS)


if __name__ == "__main__":
    main(parse_args())

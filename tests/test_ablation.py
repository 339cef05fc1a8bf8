"""recipes/ablation.py: a tiny sweep, its report, a no-op rerun, on Ray."""

import csv
import dataclasses
import json
import time
from pathlib import Path

import pytest
from conftest import ROOT, load_recipe

from fixrl.cli import build_config
from fixrl.config.learner import (
    PAPER_LEARNER,
    LearnerConfig,
    parse_learner_args,
    resolved_values,
    validate,
)
from fixrl.config.saved import fingerprint, load_learner_config, save_learner_config
from fixrl.ddpg.agent import Agent
from fixrl.experiments import ablation
from fixrl.experiments import report as ablation_report
from fixrl.experiments.cases import (
    DETECTOR_030,
    FORMER_DEFAULTS,
    IN_DEFAULT_LEVERS,
    LEVER_CASES,
    LEVER_SCREEN,
    PAPER_DETECTOR_VALUES,
)
from fixrl.training.reward_env import build_env, make_gp_filter
from fixrl.transforms.detection_change import DetectionChange
from fixrl.transforms.reward_median import RewardMedianFilter

ablation_noise = load_recipe("ablation_noise")

CASES = ("noisy", "filtered")
REPORT_FILES = (
    "report.md",
    "report.json",
    "table_ii.csv",
    "table_ii.md",
    "table_ii.json",
    "fig8_learning_curves.png",
    "fig9_cdf.png",
    "per_object.png",
)


def tiny(sweep: Path, **overrides) -> ablation.AblationConfig:
    return build_config(
        ablation.AblationConfig,
        {"preset": "tiny", "sweep_dir": str(sweep), "cases": CASES, **overrides},
        ablation.PRESETS,
    )


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    path = tmp_path_factory.mktemp("fixrl_cache")
    mp.setenv("FIXRL_CACHE", str(path))  # the runs (subprocesses) inherit it
    yield path
    mp.undo()


@pytest.fixture(scope="module")
def sweep(cache, tmp_path_factory):
    root = tmp_path_factory.mktemp("ablation") / "local"
    return root, ablation_noise.main(tiny(root))


def _mtimes(root: Path) -> dict:
    """Modification times of every file in the run folders <case>_s<seed>."""
    return {
        p: p.stat().st_mtime_ns
        for run in root.glob("*_s[0-9]*")
        for p in run.rglob("*")
        if p.is_file()
    }


def _table_rows(report: Path) -> list[dict]:
    with open(report / "table_ii.csv") as f:
        return list(csv.DictReader(f))


def test_tiny_sweep_writes_the_report(sweep):
    """2 cases x 1 seed: report.md, Table II rows (set x case) and columns, figures."""
    root, summary = sweep
    assert sorted(summary["launched"]) == sorted(f"{c}_s0" for c in CASES)
    assert summary["failed"] == [] and summary["missing"] == []
    report = root / "report"
    for name in REPORT_FILES:
        assert (report / name).stat().st_size > 0, name
    rows = _table_rows(report)
    assert [(r["set"], r["case"]) for r in rows] == [
        (s, c) for s in ("train", "test") for c in CASES
    ]
    assert {
        "mean",
        "median",
        "std",
        "mean_sd_over_seeds",
        "seeds",
        "episodes",
        "paper_mean",
    } <= set(rows[0])
    assert all(float(r["mean"]) > 0 and r["seeds"] == "1" for r in rows)
    assert rows[0]["paper_mean"] == "14.11"  # the paper's r_w, training set
    text = (report / "report.md").read_text()
    assert "Reduced budget" in text and "## Findings" in text and "14.11" in text
    commit = summary["provenance"]["noisy_s0"][0]["commit"]
    assert "## Provenance" in text and f"- noisy_s0: {commit[:10]}" in text
    checks = {c["check"]: c["passed"] for c in summary["findings"]}
    assert len(checks) == 3 and list(checks.values())[1] is None  # no supervised case
    assert set(summary["steps_to_reach"]) == set(CASES)
    for speed in summary["steps_to_reach"].values():  # the tiny runs log greedy e_p
        assert all(v != "n/a" for v in speed["greedy_per_seed"])
    noisy_check = summary["findings"][0]
    assert set(noisy_check["ci"]) == set(noisy_check["ratios"])
    for label, (lo, hi) in noisy_check["ci"].items():
        assert lo <= noisy_check["ratios"][label] <= hi
    assert "bootstrap interval" in text and "evaluation's spread only" in text
    assert "## Per object" in text
    per_object = summary["per_object"]
    assert per_object["train"] and per_object["test"]
    assert all(set(v) == set(CASES) for s in per_object.values() for v in s.values())
    assert summary["oracle_floor"]["test"]["mean_px"] < 1e-6


def test_rerun_launches_nothing(sweep):
    """The same command again skips both finished runs and touches no run file."""
    root, _ = sweep
    before = _mtimes(root)
    assert len(before) > 2 * len(CASES)
    again = ablation_noise.main(tiny(root))
    assert again["launched"] == [] and sorted(again["skipped"]) == sorted(
        f"{c}_s0" for c in CASES
    )
    assert _mtimes(root) == before


def test_other_options_in_the_same_folder_are_refused(sweep):
    """A finished run with other training options is not silently reused."""
    root, _ = sweep
    with pytest.raises(ValueError, match="total_steps: 175 -> 210"):
        ablation_noise.main(tiny(root, total_steps=210))


def test_ray_sweep_gives_the_same_report_structure(sweep, tmp_path):
    """The tiny sweep as Ray tasks on a local instance: same report structure."""
    ray = pytest.importorskip("ray")
    local_root, local = sweep
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        remote = ablation_noise.main(tiny(tmp_path / "ray", ray_address="auto"))
    finally:
        ray.shutdown()
    assert sorted(remote["launched"]) == sorted(local["launched"])
    assert remote.keys() == local.keys()
    assert remote["table"].keys() == local["table"].keys()
    ours, theirs = (_table_rows(r / "report") for r in (tmp_path / "ray", local_root))
    assert [(r["set"], r["case"]) for r in ours] == [
        (r["set"], r["case"]) for r in theirs
    ]
    for name in REPORT_FILES:
        assert (tmp_path / "ray" / "report" / name).stat().st_size > 0, name


def test_run_action_new_resume_done(tmp_path):
    """A run folder is 'new' (no checkpoint), 'resume' (checkpoint) or 'done'."""
    argv = ablation.learner_argv(tiny(tmp_path), "filtered", 0, tmp_path)
    cfg = json.loads(json.dumps(parse_learner_args(argv).__dict__))
    assert ablation.run_action(tmp_path, cfg) == "new"
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    (tmp_path / "fixation_error.csv").write_text("step,fixation_error_px\n1,3.0\n")
    assert ablation.run_action(tmp_path, cfg) == "new"
    ablation.clear_partial(tmp_path)  # what a launch does first
    assert not (tmp_path / "fixation_error.csv").exists()
    (tmp_path / "checkpoint").mkdir()
    (tmp_path / "checkpoint" / "manifest.json").write_text("{}")
    assert ablation.run_action(tmp_path, cfg) == "resume"
    (tmp_path / "evaluation").mkdir()
    for name in ("table.json", "errors_train.csv", "errors_test.csv"):
        (tmp_path / "evaluation" / name).write_text("")
    assert ablation.run_action(tmp_path, cfg) == "resume"  # no e_p log
    (tmp_path / "fixation_error.csv").write_text("step,fixation_error_px\n1,3.0\n")
    assert ablation.run_action(tmp_path, cfg) == "done"
    assert ablation.run_action(tmp_path, {**cfg, "eval_episodes": 9}) == "resume"
    # the noise's decay spelled out as the run's length is the same run
    assert cfg["exploration_decay_steps"] is None
    spelled = {**cfg, "exploration_decay_steps": cfg["total_steps"]}
    assert ablation.run_action(tmp_path, spelled) == "done"
    with pytest.raises(ValueError, match="exploration_decay_steps"):
        ablation.run_action(tmp_path, {**cfg, "exploration_decay_steps": 7})


def test_cli_passes_unknown_options_to_the_learner_and_checks_cases():
    """Unknown options join the preset's learner_args; a bad case names the choices."""
    cfg = ablation.parse_args(["--preset", "tiny", "--batch-size", "8"])
    assert cfg.learner_args == "--video-episodes 0 --wandb false --batch-size 8"
    assert ablation.learner_argv(cfg, "huber", 1, Path("x"))[-2:] == [
        "--critic-loss",
        "smooth_l1",
    ]
    with pytest.raises(ValueError, match="median_reward"):
        ablation_noise.main(ablation.parse_args(["--cases", "magic"]))


def test_extra_cases_wire_the_learner(sweep):
    """paper_filter, trimmed, huber, median_reward set the filter, loss and reward."""

    def learner(case):
        argv = ablation.learner_argv(tiny(Path("unused")), case, 0, Path("x"))
        return parse_learner_args(argv)

    cases = ("filtered", "paper_filter", "trimmed", "median_reward")
    envs = {
        case: build_env(learner(case), object_set="train", seed=0, training=True)
        for case in cases
    }
    filters = {case: make_gp_filter(learner(case)) for case in cases}
    assert filters["trimmed"].trim_iterations == 2
    assert filters["trimmed"].likelihood == "gaussian"
    assert filters["filtered"].likelihood == "student_t"
    assert filters["paper_filter"].likelihood == "gaussian"
    assert make_gp_filter(learner("supervised")) is None
    paper = envs["paper_filter"].transform
    steps = [t for t in paper if isinstance(t, DetectionChange)]
    assert steps[0].camera_joints is None  # one ||Delta q|| for both cameras
    env = envs["median_reward"]
    assert [t.window for t in env.transform if isinstance(t, RewardMedianFilter)] == [3]
    assert not filters["median_reward"].enabled  # the noisy reward underneath
    assert env.rollout(3)["next", "reward"].shape == (3, 1)
    assert Agent(learner("huber"), env.action_spec).loss.loss_function == "smooth_l1"
    for env in envs.values():
        env.close()


def test_paper_and_impulse_cases_wire_the_learner():
    """'paper' is the paper's configuration; an impulse case replaces the detector by
    the exact projection with ImpulseNoise at the case's rate and run length in the
    reward (the detector runs before it for pi's error maps alone; on the gray
    images, not at all)."""

    def learner(case):
        argv = ablation.learner_argv(tiny(Path("unused")), case, 0, Path("x"))
        return parse_learner_args(argv)

    paper = learner("paper")
    assert (paper.detector_input, paper.detector_center) == ("gray", "kde")
    assert paper.ae_occluders == 0  # the paper's plain reconstruction loss
    assert not paper.detector_floor and not paper.filter_per_camera
    assert paper.gp_likelihood == "gaussian" and paper.batch_norm == "all"
    assert not paper.shared_trunk and paper.reward == "filtered"
    cfg = learner("impulse10_run5_noisy")
    assert (cfg.reward, cfg.detection) == ("noisy", "exact")
    assert (cfg.impulse_rate, cfg.impulse_run_length) == (0.1, 5)
    env = build_env(cfg, object_set="train", seed=0, training=True)
    kinds = [type(t).__name__ for t in env.transform]
    assert kinds.index("AnomalyDetection") < kinds.index("ImpulseNoise")
    assert kinds[-1] == "ErrorMapImages"
    gray = build_env(
        dataclasses.replace(cfg, policy_input="gray"),
        object_set="train",
        seed=0,
        training=True,
    )
    kinds = [type(t).__name__ for t in gray.transform]
    assert "AnomalyDetection" not in kinds and "ImpulseNoise" in kinds
    gray.close()
    noise = next(t for t in env.transform if type(t).__name__ == "ImpulseNoise")
    assert (noise.rate, noise.run_length) == (0.1, 5)
    assert env.rollout(3)["next", "reward"].shape == (3, 1)
    env.close()
    assert "impulse0_run5_noisy" not in ablation.CASES  # rate 0: one case
    with pytest.raises(ValueError, match="has none"):
        validate(
            parse_learner_args(["--reward", "supervised", "--impulse-rate", "0.1"])
        )


def _fake_runs(root: Path, errors: dict[str, list[list[float]]]) -> dict:
    """Run folders with a config and evaluation/errors_{train,test}.csv only, per
    case and seed."""
    runs = {}
    for case, seeds in errors.items():
        runs[case] = []
        for i, e in enumerate(seeds):
            ev = root / f"{case}_s{i}" / "evaluation"
            ev.mkdir(parents=True)
            save_learner_config(
                LearnerConfig(total_steps=350, seed=i), ev.parent / "config.json"
            )
            for object_set in ("train", "test"):
                (ev / f"errors_{object_set}.csv").write_text(
                    "fixation_error_px\n" + "\n".join(map(str, e)) + "\n"
                )
            runs[case].append(ev.parent)
    return runs


def test_bootstrap_intervals_bracket_the_ratios(tmp_path):
    """Constant errors give a point interval; seeds that differ give a wide one."""
    runs = _fake_runs(
        tmp_path,
        {
            "noisy": [[2.0, 4.0, 6.0, 4.0]] * 2,
            "filtered": [[2.0, 2.0, 2.0]] * 2,
            "supervised": [[2.0, 2.0], [20.0, 20.0]],
        },
    )
    checks = ablation_report.findings(
        ablation_report.table_ii(runs), ablation_report.bootstrap_means(runs, 500)
    )
    noisy, filtered, generalisation = checks
    shares = ablation_report.table_ii(runs)["train"]["noisy"]["below_px"]
    assert shares == {"5": 0.75, "10": 1.0}  # episodes 2, 4, 6, 4 in both seeds
    lo, hi = noisy["ci"]["train: noisy/filtered"]
    assert 1.0 <= lo < 2.0 < hi <= 3.0 and noisy["passed"]
    # supervised seed means 2 and 20: the seed draw sets filtered/supervised
    # to 1, 2/11 or 1/10; the point estimate 2/11 fails, the interval straddles
    assert filtered["ci"]["test: filtered/supervised"] == pytest.approx([0.1, 1.0])
    assert not filtered["passed"]
    assert filtered["ci_verdict"]["test: filtered/supervised"] == "straddles"
    # the seed draw is shared by train and test: each policy stays paired with itself
    assert generalisation["ci"]["supervised: test/train"] == pytest.approx([1.0, 1.0])
    assert generalisation["ci_verdict"]["supervised: test/train"] == "inside"
    verdict = ablation_report._ci_verdict
    assert verdict(1.6, 2.0, (1.5, float("inf"))) == "inside"
    assert verdict(0.9, 1.6, (1.5, float("inf"))) == "straddles"
    assert verdict(0.9, 1.2, (1.5, float("inf"))) == "outside"


def test_report_states_the_true_seeds_and_episodes_of_each_case(tmp_path):
    """Unequal seeds and episode counts: each case's own counts, not the minimum
    over cases or the first seed's."""
    runs = _fake_runs(
        tmp_path,
        {"noisy": [[2.0] * 4, [3.0] * 2], "filtered": [[2.0] * 3]},
    )
    table = ablation_report.table_ii(runs)
    assert table["train"]["noisy"]["seeds"] == 2
    assert table["train"]["noisy"]["episodes_per_seed"] == [4, 2]
    assert table["test"]["filtered"]["episodes_per_seed"] == [3]
    assert table["train"]["noisy"]["below_px"] == {"5": 1.0, "10": 1.0}
    used = ablation_report.budget(runs)
    assert used["seeds"] == {"noisy": 2, "filtered": 1} and used["reduced"]
    lines = [ablation_report.budget_line(c, e) for c, e in used["cases"].items()]
    assert lines == [
        "noisy: 2 seeds, 350 steps, 4 + 2 episodes per set",
        "filtered: 1 seed, 350 steps, 3 episodes per set",
    ]
    markdown = ablation_report.write_table(table, tmp_path)
    assert "| seeds × episodes | 2 × (4, 2) | 1 × 3 | 2 × (4, 2) | 1 × 3 |" in markdown


def test_learning_curve_reads_the_gzip_copy(tmp_path):
    """docs/results/ keeps fixation_error.csv gzipped; the report reads it the same."""
    import gzip

    text = "step,fixation_error_px\n1,2.0\n2,3.0\n2,4.0\n"  # step 2 logged twice
    (tmp_path / "fixation_error.csv").write_text(text)
    plain = ablation_report.load_curve(tmp_path)
    (tmp_path / "fixation_error.csv").unlink()
    with gzip.open(tmp_path / "fixation_error.csv.gz", "wt") as f:
        f.write(text)
    packed = ablation_report.load_curve(tmp_path)
    for a, b in zip(plain, packed, strict=True):
        assert a.tolist() == b.tolist()
    assert packed[1].tolist() == [2.0, 4.0]  # the last of a step logged twice


def test_help_prints_with_percent_signs_in_the_option_texts():
    """argparse %-formats help texts; the options' docstrings say '30 %'."""
    import subprocess
    import sys

    recipe = Path(ablation_noise.__file__)
    out = subprocess.run(
        [sys.executable, str(recipe), "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    text = " ".join(out.split())  # argparse wraps the lines
    assert (
        "10 or 30 % of each camera's steps" in text
        and "{impulse,levers,quick,tiny}" in text
    )


def test_export_copies_what_the_report_reads(sweep, tmp_path):
    """A run's copy for docs/results/ gives the same table and curve, without the
    checkpoint or the video."""
    root, _ = sweep
    runs = {case: [root / f"{case}_s0"] for case in CASES}
    copies = {
        case: [ablation_report.export_run(dirs[0], tmp_path)]
        for case, dirs in runs.items()
    }
    assert ablation_report.table_ii(copies) == ablation_report.table_ii(runs)
    for case in CASES:
        original, copy = runs[case][0], copies[case][0]
        assert (copy / "fixation_error.csv.gz").exists()
        for a, b in zip(
            ablation_report.load_curve(original),
            ablation_report.load_curve(copy),
            strict=True,
        ):
            assert a.tolist() == b.tolist()
        assert (copy / "config.json").read_text() == (
            original / "config.json"
        ).read_text()
    assert not list(tmp_path.rglob("checkpoint*")) and not list(tmp_path.rglob("*.gif"))
    packed = copies[CASES[0]][0] / "fixation_error.csv.gz"
    first = packed.read_bytes()
    time.sleep(1.1)  # gzip stores seconds: a timestamped header would differ now
    ablation_report.export_run(runs[CASES[0]][0], tmp_path)
    assert packed.read_bytes() == first, "a re-export changed the committed copy"
    with pytest.raises(ValueError, match="no finished evaluation"):
        ablation_report.export_run(tmp_path / "empty", tmp_path / "out")


def test_a_linked_copy_is_reported_and_exported_under_its_link(sweep, tmp_path):
    """A committed copy linked into a sweep (scripts/table2.sh) is a finished run under
    the link's name, is never retrained or re-evaluated in place, and exporting a run
    onto itself or onto a link to it copies nothing."""
    root, _ = sweep
    copy = ablation_report.export_run(root / f"{CASES[0]}_s0", tmp_path / "docs")
    other = tmp_path / "sweep"
    other.mkdir()
    (other / f"{CASES[1]}_s0").symlink_to(copy)  # another case's run, linked
    cfg = tiny(other, cases=(CASES[1],), seeds=(0,))
    argv = ablation.learner_argv(tiny(root), CASES[0], 0, copy)
    expected = json.loads(json.dumps(parse_learner_args(argv).__dict__))
    # the linked copy's options are CASES[0]'s: the sweep's own check refuses them
    with pytest.raises(ValueError, match="other options"):
        ablation.plan(cfg)
    (run,) = ablation.plan(tiny(other, cases=(CASES[1],), seeds=(0,), report_only=True))
    assert run.run_dir.name == f"{CASES[1]}_s0" and run.action == "done"
    # an exported copy has no checkpoint: a changed evaluation is refused, not rerun
    assert ablation.run_action(copy, expected) == "done"
    with pytest.raises(ValueError, match="without its checkpoint"):
        ablation.run_action(copy, {**expected, "eval_episodes": 9})
    before = _mtimes(tmp_path / "docs")
    assert ablation_report.export_run(copy, copy.parent) == copy
    linked = other / f"{CASES[1]}_s0"
    out = tmp_path / "out"
    out.mkdir()
    (out / linked.name).symlink_to(copy)
    assert ablation_report.export_run(linked, out) == out / linked.name
    assert _mtimes(tmp_path / "docs") == before and (out / linked.name).is_symlink()


def test_case_seeds_give_one_case_its_own_seeds(tmp_path):
    """--case-seeds paper=0: the paper's configuration at one seed beside 3-seed cases;
    a malformed entry names the form."""
    cfg = ablation.parse_args(
        [
            "--cases",
            "noisy",
            "paper",
            "--case-seeds",
            "paper=0",
            "--sweep-dir",
            str(tmp_path),
        ]
    )
    names = [run.run_dir.name for run in ablation.plan(cfg)]
    assert names == ["noisy_s0", "noisy_s1", "noisy_s2", "paper_s0"]
    for bad in ("paper", "paper=x", "magic=0", "paper=0,0"):
        with pytest.raises(ValueError, match="case=seed"):
            ablation.parse_args(["--cases", "paper", "--case-seeds", bad])


def test_a_verdict_follows_the_intervals_not_the_point_estimates():
    """PASS only when every interval is inside the target, FAIL when one is outside,
    'not resolved' when one straddles a bound; without intervals it says so."""
    verdict = ablation_report.interval_verdict
    check = {"passed": True, "ci_verdict": {"a": "inside", "b": "inside"}}
    assert verdict(check, True) == "PASS"
    check["ci_verdict"]["b"] = "straddles"
    assert verdict(check, True) == "not resolved"
    check["ci_verdict"]["a"] = "outside"
    assert verdict(check, True) == "FAIL"
    assert verdict({"passed": False}, True) == "FAIL (point estimates only)"
    assert verdict(check, False) == "n/a (a case is missing)"


def _case_config(case: str, seed: int = 0) -> LearnerConfig:
    return parse_learner_args([*ablation.CASES[case], "--seed", str(seed)])


def test_paper_case_reproduces_the_committed_paper_runs():
    """The defaults changed in 0.3.0; the ``paper`` case still gives the options of
    the Table II paper runs of 0.2.0 exactly (their checkpoint fingerprint),
    ``lever_combined`` and ``lever_anomaly_input`` those of their seeds, ``filtered``
    those of ``lever_denoising_silhouette``'s, and ``supervised`` with 0.3.0's first
    detector those of the error maps' supervised runs."""
    results = ROOT / "docs" / "results"
    for case, folder in (
        ("paper", results / "table2" / "paper_s0"),
        ("lever_combined", results / "table2_combined" / "lever_combined_s1"),
        ("lever_anomaly_input", results / "table2_anomaly" / "lever_anomaly_input_s1"),
        ("filtered", results / "table2_denoising" / "lever_denoising_silhouette_s1"),
    ):
        saved = load_learner_config(folder / "config.json")
        assert fingerprint(_case_config(case, saved.seed)) == fingerprint(saved)
    saved = load_learner_config(results / "table2_maps/supervised_s1/config.json")
    first = [*ablation.CASES["supervised"], *DETECTOR_030, "--seed", str(saved.seed)]
    assert fingerprint(parse_learner_args(first)) == fingerprint(saved)
    assert fingerprint(_case_config("supervised", saved.seed)) != fingerprint(saved)
    paper = _case_config("paper")
    # the learner before 0.3.0, with the paper's detector in place of 0.2.0's
    expected = {**PAPER_LEARNER, **PAPER_DETECTOR_VALUES}
    assert {k: getattr(paper, k) for k in expected} == expected
    assert (paper.batch_size, paper.random_steps, paper.policy_normalize) == (
        16,
        0,
        False,
    )


def test_the_default_learner_holds_the_in_default_levers():
    """``filtered`` (the default) runs what ``lever_denoising_silhouette`` ran,
    ``lever_anomaly_input`` the same on the plain colour detector and
    ``lever_combined`` that on the gray images; a lever gives the default's
    options exactly when the default holds it (``IN_DEFAULT_LEVERS``, none of them
    screened)."""

    def resolved(case):  # the noise decays over the run when no length is given
        return resolved_values(dataclasses.asdict(_case_config(case)))

    default = resolved("filtered")
    assert default == resolved("lever_denoising_silhouette")
    # the earlier defaults of 0.3.0: the plain colour detector, on the error maps
    # and on the gray images
    plain = {**default, "ae_occluders": 0.0, "detector_center": "blob"}
    assert plain == resolved("lever_anomaly_input")
    assert {**plain, "policy_input": "gray"} == resolved("lever_combined")
    # ... so a run of either resumes and is skipped as the other
    same = fingerprint(_case_config("filtered"))
    assert same == fingerprint(_case_config("lever_denoising_silhouette"))
    assert same != fingerprint(_case_config("lever_anomaly_input"))
    assert same != fingerprint(_case_config("lever_td3"))
    for case in LEVER_CASES:
        assert (resolved(case) == default) == (case in IN_DEFAULT_LEVERS), case
    assert set(LEVER_SCREEN[1:]).isdisjoint((*IN_DEFAULT_LEVERS, *FORMER_DEFAULTS))
    assert LEVER_SCREEN[0] == "filtered"


def test_report_only_reads_the_runs_of_an_older_default():
    """The committed 0.2.0 Table II runs ran the learner before 0.3.0's defaults: a
    sweep that would train refuses their folders, a report-only one reads them."""
    table = ROOT / "docs" / "results" / "table2"
    cases = {"cases": ("noisy", "filtered", "supervised"), "sweep_dir": str(table)}
    cfg = build_config(ablation.AblationConfig, {**cases, "report_only": True})
    runs = ablation.plan(cfg)
    assert [r.action for r in runs] == ["done"] * 9
    with pytest.raises(ValueError, match="batch_size: 16 -> 32"):
        ablation.plan(build_config(ablation.AblationConfig, cases))

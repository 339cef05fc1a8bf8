"""The Table II report on synthetic run folders: known errors in, known table,
ratios, verdicts, learning speed and budget out (no training, no MuJoCo)."""

import json
from pathlib import Path

import numpy as np
import pytest

from fixrl.config.learner import LearnerConfig
from fixrl.config.saved import save_learner_config
from fixrl.experiments.report import write_report
from fixrl.experiments.table2_stats import sets_of
from fixrl.training.logs import GREEDY_KEY
from fixrl.training.run_folder import RunFolder

# per case: the e_p level of its evaluation episodes (train, test, eval) and of
# its greedy curve; seed s adds s * SEED_STEP to every error
LEVELS = {
    "noisy": (6.0, 7.0, 8.0),
    "filtered": (2.0, 2.2, 3.5),
    "supervised": (2.0, 2.1, 2.5),
}
SEED_STEP, SEEDS, EPISODES, STEPS = 0.1, (0, 1, 2), 40, 350
GREEDY_BELOW_FROM = {"noisy": None, "filtered": 200, "supervised": 100}


def _episode_errors(level: float, seed: int, object_set: str) -> np.ndarray:
    """Errors of mean exactly ``level + seed * SEED_STEP``, a little spread."""
    spread = np.linspace(-0.5, 0.5, EPISODES) * (1.0 if object_set == "train" else 2)
    return level + seed * SEED_STEP + spread


def _synthetic_run(
    root: Path, case: str, seed: int, sets=("train", "test", "eval")
) -> Path:
    run = RunFolder(root / f"{case}_s{seed}")
    run.evaluation.mkdir(parents=True)
    cfg = LearnerConfig(reward=case, seed=seed, total_steps=STEPS, eval_episodes=40)
    save_learner_config(cfg, run.config)
    steps = np.arange(1, STEPS + 1)
    curve = 40.0 * np.exp(-steps / 80.0) + LEVELS[case][0]
    rows = "".join(f"{s},{e}\n" for s, e in zip(steps, curve, strict=True))
    (run.path / "fixation_error.csv").write_text("step,fixation_error_px\n" + rows)
    per_object = {}
    for i, object_set in enumerate(sets):
        errors = _episode_errors(LEVELS[case][i], seed, object_set)
        text = "\n".join(f"{e:.6f}" for e in errors)
        run.errors(object_set).write_text("fixation_error_px\n" + text + "\n")
        half = EPISODES // 2
        per_object[object_set] = {
            "cube": {"mean": float(errors[:half].mean())},
            "ball": {"mean": float(errors[half:].mean())},
        }
    run.per_object.write_text(json.dumps(per_object))
    (run.evaluation / "table.json").write_text("{}")
    run.scalars.mkdir(parents=True)
    below = GREEDY_BELOW_FROM[case]
    greedy = [(s, 3.0 if below is not None and s >= below else 9.0) for s in (50, 100)]
    greedy += [(s, 3.0 if below is not None and s >= below else 9.0) for s in (200,)]
    greedy += [(300, 3.0 if below is not None else 9.0)]
    run.scalar(GREEDY_KEY).write_text("".join(f"{s},{v}\n" for s, v in greedy))
    return run.path


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    runs = {c: [_synthetic_run(root, c, s) for s in SEEDS] for c in LEVELS}
    summary = write_report(root / "report", runs, oracle_placements=0, bootstrap=300)
    return root / "report", summary


def test_table_ii_is_the_seed_average_of_each_runs_statistics(report):
    _, summary = report
    for i, object_set in enumerate(("train", "test")):
        for case, levels in LEVELS.items():
            row = summary["table"][object_set][case]
            seed_means = [levels[i] + s * SEED_STEP for s in SEEDS]
            assert row["mean"] == pytest.approx(np.mean(seed_means))
            # seed means 0.1 apart: their population sd is 0.1 * sqrt(2/3)
            assert row["mean_sd"] == pytest.approx(0.1 * (2 / 3) ** 0.5)
            assert row["seeds"] == 3 and row["episodes_per_seed"] == [EPISODES] * 3


def test_ratios_and_verdicts_follow_the_table_and_its_intervals(report):
    _, summary = report
    checks = {c["check"].split()[0]: c for c in summary["findings"]}
    table = summary["table"]
    noisy = checks["noisy"]
    assert noisy["ratios"]["train: noisy/filtered"] == pytest.approx(
        table["train"]["noisy"]["mean"] / table["train"]["filtered"]["mean"]
    )
    # about 3x, far above the 1.5x bound, with a narrow spread: its interval clears it
    assert noisy["verdict"] == "PASS"
    for lo, hi in noisy["ci"].values():
        assert 1.5 < lo < hi
    assert checks["filtered"]["verdict"] == "PASS"  # within 10 % of supervised
    # every test set within 17 % of its training set: inside the 30 % band
    assert checks["test"]["ratios"]["noisy: test/train"] == pytest.approx(7.1 / 6.1)
    assert checks["test"]["verdict"] == "PASS"


def test_learning_speed_is_read_from_the_greedy_curve(report):
    _, summary = report
    speed = summary["steps_to_reach"]
    assert speed["noisy"]["greedy_per_seed"] == [None] * 3  # never stays below
    assert speed["filtered"]["greedy_per_seed"] == [200] * 3
    assert speed["supervised"]["greedy_per_seed"] == [100] * 3


def test_the_budget_and_the_markdown_state_what_the_runs_used(report):
    report_dir, summary = report
    used = summary["budget"]
    assert used["total_steps"] == [STEPS] and used["eval_episodes"] == [EPISODES]
    assert used["reduced"]  # below the paper's 150,000 steps and 2000 episodes
    text = (report_dir / "report.md").read_text()
    assert "Reduced budget" in text
    assert f"{summary['table']['train']['noisy']['mean']:.2f}" in text
    per_object = summary["per_object"]["train"]
    assert set(per_object) == {"cube", "ball"}
    assert per_object["cube"]["filtered"] < per_object["ball"]["filtered"]


def test_the_evaluation_set_is_reported_where_every_run_has_it(report, tmp_path):
    """Every synthetic run was evaluated on the evaluation-only set: Table II, the
    per-object table, the budget and the markdown carry it, and its check (at most
    1.3x the test set) fails on the filtered case (3.6 / 2.3 px) only. A run
    without it leaves it out of the report."""
    report_dir, summary = report
    assert list(summary["table"]) == ["train", "test", "eval"]
    assert summary["table"]["eval"]["filtered"]["mean"] == pytest.approx(3.6)
    assert set(summary["per_object"]["eval"]) == {"cube", "ball"}
    assert (
        summary["budget"]["cases"]["noisy"]["episodes_per_seed"]["eval"]
        == [EPISODES] * 3
    )
    check = next(c for c in summary["findings"] if c["check"].startswith("evaluation"))
    assert check["ratios"]["filtered: eval/test"] == pytest.approx(3.6 / 2.3)
    assert check["ci_verdict"]["noisy: eval/test"] == "inside"
    assert check["ci_verdict"]["filtered: eval/test"] == "outside"
    assert check["verdict"] == "FAIL"
    assert "eval filtered (r_wf)" in (report_dir / "report.md").read_text()
    runs = {"filtered": [_synthetic_run(tmp_path, "filtered", 0)]}
    assert sets_of(runs) == ("train", "test", "eval")
    runs["filtered"].append(_synthetic_run(tmp_path, "filtered", 1, ("train", "test")))
    assert sets_of(runs) == ("train", "test")

"""studies/changing_scene_report.py on synthetic run folders: known final errors,
detection curves and drop counts in, known ratios, recovery and drop rates out."""

import json
from pathlib import Path

import pytest
from conftest import load_study

from fixrl.config.learner import LearnerConfig
from fixrl.config.saved import save_learner_config
from fixrl.training.logs import GREEDY_KEY
from fixrl.training.run_folder import RunFolder

CHANGE, STEPS = 1000, 2000


def _module():
    return load_study("changing_scene_report")


def _run(root: Path, arm: str, final: float, jump: float, back_at: int) -> str:
    """A finished run: e_p ``final`` on both sets; detection at 1 px, ``jump`` px
    from the change until ``back_at``; 1 drop per 100 steps, 5 after the change."""
    run = RunFolder(root / arm)
    run.evaluation.mkdir(parents=True)
    changes = () if arm == "no_change" else (f"{CHANGE}:light_intensity=0.6",)
    cfg = LearnerConfig(total_steps=STEPS, scene_changes=changes, eval_episodes=10)
    save_learner_config(cfg, run.config)
    curve = "".join(f"{s},{30.0 / s**0.5}\n" for s in range(1, STEPS + 1))
    (run.path / "fixation_error.csv").write_text("step,fixation_error_px\n" + curve)
    for s in ("train", "test"):
        run.errors(s).write_text("fixation_error_px\n" + f"{final}\n" * 10)
    table = {s: {"mean": final, "median": final, "std": 0.0, "n": 10} for s in
             ("train", "test")}  # fmt: skip
    (run.evaluation / "table.json").write_text(json.dumps(table))
    objects = {s: {"box": final, "ball": 2 * final} for s in ("train", "test")}
    (run.evaluation / "per_object.json").write_text(
        json.dumps(
            {s: {k: {"mean": v} for k, v in o.items()} for s, o in objects.items()}
        )
    )
    run.scalars.mkdir(parents=True)
    steps = range(100, STEPS + 1, 100)
    near = [(s, jump if CHANGE < s < back_at else 1.0) for s in steps]
    run.scalar("detection_near_px").write_text("".join(f"{s},{v}\n" for s, v in near))
    dropped, count = [], 0.0
    for s in steps:
        count += 5.0 if s > CHANGE else 1.0
        dropped.append((s, count))
    text = "".join(f"{s},{v}\n" for s, v in dropped)
    run.scalar("transitions_filtered_out").write_text(text)
    run.scalar(GREEDY_KEY).write_text("1000,3.0\n2000,2.0\n")
    return f"{arm}={run.path}"


def test_the_report_compares_the_arms_to_the_run_without_change(tmp_path):
    report_module = _module()
    runs = [
        _run(tmp_path, "no_change", 2.0, 1.0, 0),
        _run(tmp_path, "frozen", 3.0, 8.0, 10**9),
        _run(tmp_path, "adaptive", 2.2, 4.0, 1400),
    ]
    out = tmp_path / "report"
    exported = tmp_path / "exported"
    argv = ["--runs", *runs, "--out", str(out), "--export", str(exported)]
    argv += ["--smooth-steps", "100"]  # one logged point: the curves as they are
    report = report_module.main(argv)
    assert (exported / "adaptive" / "fixation_error.csv.gz").exists()
    assert report["arms"]["adaptive"]["folder"] == str(exported / "adaptive")
    assert report["change_steps"] == [CHANGE]
    arms = report["arms"]
    assert arms["frozen"]["ratio_to_reference"] == {"train": 1.5, "test": 1.5}
    assert not arms["frozen"]["within_target"] and arms["adaptive"]["within_target"]
    assert arms["adaptive"]["detection"]["median_before_px"] == 1.0
    # the last third of the steps: 1400-2000, where the adaptive arm is back at 1 px
    assert arms["adaptive"]["detection_late_px"] == 1.0
    assert arms["frozen"]["detection_late_px"] == 8.0
    assert arms["frozen"]["dropped_late_per_step"] == pytest.approx(0.05)
    objects = report["object_ratio_to_reference"]["frozen"]["test"]
    assert objects == {"box": 1.5, "ball": 1.5}
    assert arms["adaptive"]["detection"]["steps_to_recover"] == 400
    assert arms["frozen"]["detection"]["recovered_at_step"] is None
    dropped = arms["frozen"]["dropped_per_step"]
    assert dropped["before"] == pytest.approx(0.01)
    assert dropped["after"] == pytest.approx(0.05)
    for name in ("report.json", "report.md", "changing_scene.png"):
        assert (out / name).exists()
    assert (
        "| adaptive | 2000 | 2.20 | 2.20 | 1.10 / 1.10 |"
        in (out / "report.md").read_text()
    )
    with pytest.raises(SystemExit):
        report_module.main(["--runs", f"x={tmp_path / 'missing'}", "--out", str(out)])


def test_runs_without_a_change_are_compared_per_object(tmp_path):
    """A cluttered table against the paper's: no change steps, the ratios and the
    per-object worst against --within."""
    report_module = _module()
    root = tmp_path / "runs"
    runs = [_run(root, "no_change", 2.0, 1.0, 0)]
    (root / "clutter").mkdir(parents=True)
    clutter = _run(root / "clutter", "no_change", 2.8, 1.0, 0)  # no change: a twin
    runs.append("clutter=" + clutter.partition("=")[2])
    out = tmp_path / "report"
    argv = ["--runs", *runs, "--out", str(out), "--within", "0.3"]
    report = report_module.main(argv + ["--smooth-steps", "100"])
    assert report["change_steps"] == []
    assert report["arms"]["clutter"]["ratio_to_reference"]["train"] == pytest.approx(
        1.4
    )
    assert not report["arms"]["clutter"]["within_target"]
    text = (out / "report.md").read_text()
    assert text.startswith("No run changes its scene")
    group = report["groups"]["clutter"]  # every episode of a run is the same: no spread
    assert group["ratio"]["test"] == pytest.approx(1.4)
    assert group["ratio_ci95"]["test"] == pytest.approx([1.4, 1.4])
    assert group["verdict"]["test"] == "outside"
    assert report["groups"]["no_change"]["verdict"]["train"] == "inside"
    assert "| clutter | train | box | 1.40 | 2 of 2 |" in text


def test_the_rolling_median_spans_the_given_steps():
    from fixrl.experiments.scene_change import rolling_median

    points = [(100, 1.0), (200, 9.0), (300, 2.0), (400, 3.0)]
    assert rolling_median(points, 100) == points
    assert rolling_median(points, 250) == [(100, 1.0), (200, 5.0), (300, 2.0),
                                           (400, 3.0)]  # fmt: skip


def test_an_arm_with_a_set_the_reference_lacks_and_a_target_of_no_worse(tmp_path):
    """A lever evaluated also on the eval set, beside a reference that was not: its
    eval column shows, the reference's reads "–", the ratios cover the shared sets;
    --within 0 asks for no worse than the reference."""
    report_module = _module()
    root = tmp_path / "runs"
    runs = [_run(root, "no_change", 2.0, 1.0, 0)]
    (root / "lever").mkdir(parents=True)
    lever = _run(root / "lever", "no_change", 1.5, 1.0, 0).partition("=")[2]
    run = RunFolder(Path(lever))
    run.errors("eval").write_text("fixation_error_px\n" + "7.0\n" * 10)
    table = json.loads((run.evaluation / "table.json").read_text())
    table["eval"] = {"mean": 7.0, "median": 7.0, "std": 0.0, "n": 10}
    (run.evaluation / "table.json").write_text(json.dumps(table))
    runs.append(f"lever={lever}")
    out = tmp_path / "report"
    argv = ["--runs", *runs, "--out", str(out), "--within", "0"]
    report = report_module.main(argv + ["--smooth-steps", "100"])
    group = report["groups"]["lever"]
    assert set(group["ratio"]) == {"train", "test"}
    assert group["ratio"]["train"] == pytest.approx(0.75)
    assert group["verdict"]["train"] == "inside"
    text = (out / "report.md").read_text()
    assert "| lever | 2000 | 1.50 | 1.50 | 7.00 |" in text
    assert "| no_change | 2000 | 2.00 | 2.00 | – |" in text

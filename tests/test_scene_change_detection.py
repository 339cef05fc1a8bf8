"""studies/scene_change_detection.py: the detector through a change of scene, frozen,
adaptive and re-pretrained, on the same frames (tiny autoencoders, a short run)."""

import json

import pytest
from conftest import load_study


def _module():
    return load_study("scene_change_detection")


def test_recovery_is_the_first_window_from_which_the_median_stays_in_bound():
    study = _module()
    medians = [9.0, 1.0, 1.2, 1.0, 6.0, 1.4, 2.0, 1.4, 1.3]  # change after step 400
    windows = [
        {"step": 100 * (i + 1), "detection_near_px": m, "dropped": 0.01 * i}
        for i, m in enumerate(medians)
    ]
    out = study.summarise(windows, change_at=400, bound=1.5)
    assert out["median_before_px"] == 1.0  # the windows ending at 200-400
    assert out["peak_after_px"] == 6.0 and out["median_end_px"] == 1.3
    assert out["recovered_at_step"] == 800 and out["steps_to_recover"] == 400
    assert out["dropped_after"] == pytest.approx(0.06)
    never = study.summarise(windows[:7], change_at=400, bound=1.5)
    assert never["recovered_at_step"] is None


def test_the_three_arms_run_on_the_same_frames(tmp_path, monkeypatch):
    """Before the change the frozen and re-pretrained arms detect alike (the same
    autoencoders, the same placements); the study writes its JSON and figure; a
    change after the run's end is refused."""
    monkeypatch.setenv("FIXRL_CACHE", str(tmp_path / "cache"))
    study = _module()
    out = tmp_path / "study"
    argv = ["--steps", "210", "--change-at", "105", "--window", "35"]
    argv += ["--adapt-every", "35", "--out", str(out)]
    argv += ["--learner", "preset=tiny", "n_gp=70"]
    results = study.main(argv)
    assert set(results) == {"frozen", "adaptive", "repretrain"}
    frozen, again = results["frozen"]["windows"], results["repretrain"]["windows"]
    assert len(frozen) == 6 and [w["step"] for w in frozen][:3] == [35, 70, 105]
    key = "detection_near_px"
    assert [w.get(key) for w in frozen[:3]] == [w.get(key) for w in again[:3]]
    assert any("background_drift_left" in w for w in results["adaptive"]["windows"])
    assert any("dropped" in w for w in frozen)
    saved = json.loads((out / "study.json").read_text())
    assert set(saved["arms"]["adaptive"]["summary"]) >= {"recovered_at_step"}
    assert (out / "detection.png").exists()
    with pytest.raises(SystemExit):
        study.main(["--steps", "100", "--change-at", "100", "--out", str(out)])

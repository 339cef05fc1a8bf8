"""studies/mask_centroid.py re-tabulated from its own offsets (``--measured``): the
per-set means over objects and their ratios to the test set's, on synthetic files
(no rendering)."""

from __future__ import annotations

import json

import pytest
from conftest import load_study


def _write(path, data):
    path.write_text(json.dumps(data))
    return path


def _offsets(px: dict) -> dict:
    return {
        obj: {"median_px": v, "p90_px": v, "median_du_dv_left": [0, 0], "placements": 3}
        for obj, v in px.items()
    }


def test_set_means_bound_what_a_set_can_reach(tmp_path):
    study = load_study("mask_centroid")
    measured = _write(
        tmp_path / "measured.json",
        {
            "options": {"sets": "x", "placements": "3", "threshold": "10", "seed": "4"},
            "sets": {
                "test": _offsets({"a": 1.0, "b": 3.0}),
                "eval": _offsets({"c": 2.0, "d": 6.0, "e": 1.0}),
            },
        },
    )
    near = {o: {"median_px": v} for o, v in dict(a=2, b=2, c=4, d=8, e=3).items()}
    detection = _write(
        tmp_path / "study.json",
        {"variants": {"v": {"near": {"per_object": near}}}},
    )
    policy = _write(
        tmp_path / "per_object.json",
        {
            "test": {"a": {"mean": 2.0}, "b": {"mean": 4.0}},
            "eval": {"c": {"mean": 9.0}},
        },
    )
    out = tmp_path / "out"
    result = study.main(
        [
            *("--measured", str(measured), "--detection", str(detection)),
            *("--variant", "v", "--policy", str(policy), "--out", str(out)),
        ]
    )
    means = result["set_means"]
    assert means["test"] == {"mask_px": 2.0, "detector_px": 2.0, "policy_px": 3.0}
    assert means["eval"]["mask_px"] == 3.0 and means["eval"]["detector_px"] == 5.0
    assert means["eval"]["policy_px"] is None  # d and e have no policy figure
    assert means["eval"]["over_test"] == {
        "mask_px": 1.5,
        "detector_px": 2.5,
        "policy_px": None,
    }
    assert result["options"]["seed"] == "4"  # the offsets' own provenance
    assert result["sets"] == json.loads(measured.read_text())["sets"]
    table = (out / "table.md").read_text()
    assert "| eval | **over the test set's** | 1.50x | 2.50x | - |" in table
    assert (out / "mask_centroid.png").stat().st_size > 0


def test_a_missing_measured_file_is_named(tmp_path):
    study = load_study("mask_centroid")
    missing = tmp_path / "nope.json"
    with pytest.raises(SystemExit, match="nope.json: no such file"):
        study.main(["--measured", str(missing), "--out", str(tmp_path / "o")])

"""One command-line style: every entry point reads a dataclass through
``fixrl.cli.parse``, bool options as ``--flag false``, values checked at parse time."""

import ast
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import pytest
import torch
from conftest import ROOT

from fixrl.cli import POSITIONAL, parse
from fixrl.envs import show
from fixrl.options import NON_EMPTY, Range
from fixrl.pretrain.__main__ import parse_args as pretrain_args
from fixrl.training import convert_checkpoint, policy_file

FOLDERS = ("fixrl", "benchmarks", "studies", "examples", "scripts", "recipes")


def _load_script(relative: str):
    """A script as a module, from its file (dataclasses resolve their module by
    name, hence the entry in ``sys.modules``)."""
    name = "fixrl_script_" + Path(relative).stem
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / relative)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def _refused(capsys, read, argv) -> str:
    """What ``read(argv)`` writes to stderr when it exits with argparse's status 2."""
    with pytest.raises(SystemExit) as exit_:
        read(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def test_only_fixrl_cli_imports_argparse():
    found = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path == ROOT / "fixrl" / "cli.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module]
                if any(n.split(".")[0] == "argparse" for n in names):
                    found.append(str(path.relative_to(ROOT)))
    assert not found, found


def test_the_pretraining_command_line(capsys):
    cfg = pretrain_args(["--progress", "false", "--detector-input", "rgb"])
    assert cfg.progress is False
    assert cfg.grid.detector_input == "rgb" and cfg.model.channels == 3
    assert pretrain_args([]).progress is True
    assert "--detector-input" in _refused(
        capsys, pretrain_args, ["--detector-input", "blue"]
    )
    assert "--epochs" in _refused(capsys, pretrain_args, ["--epochs", "0"])
    err = _refused(capsys, pretrain_args, ["--grid", "0"])
    assert "--grid" in err and "[1, inf)" in err


def test_a_benchmark_command_line(capsys):
    bench = _load_script("benchmarks/bench_reward.py")
    a = parse(bench.Options, ["--stacked", "false", "--center", "blob", "--floor"])
    assert (a.stacked, a.center, a.floor) == (False, "blob", True)
    assert parse(bench.Options, []) == bench.Options()
    read = lambda argv: parse(bench.Options, argv)  # noqa: E731
    assert "--center" in _refused(capsys, read, ["--center", "mean"])
    assert "--repeats" in _refused(capsys, read, ["--repeats", "0"])
    assert "--no-stacked" in _refused(capsys, read, ["--no-stacked"])
    train = _load_script("benchmarks/bench_train.py")
    typed = train.adapt_overrides(("adapt_lr=0.001", "adapt_updates=2"))
    assert typed == {"adapt_lr": 0.001, "adapt_updates": 2}
    for bad in ("adapt_background=true", "adapt_lr", "lr=1"):
        assert "--adapt" in _refused(capsys, train.adapt_overrides, (bad,))
    # a case's own options, less the bench's window (its warm-up and budget)
    case = train.case_overrides("paper")
    assert case["batch_size"] == 16 and case["policy_normalize"] is False
    assert "learning_starts" not in case and "random_steps" not in case
    # the 0.3.0 levers on the gray images, whose noise decays over 150,000 steps
    plain = {"ae_occluders": 0.0, "detector_center": "blob"}  # 0.3.0's first detector
    combined = train.case_overrides("lever_combined")
    assert combined == {
        "exploration_decay_steps": 150_000,
        "policy_input": "gray",
        **plain,
    }
    assert train.case_overrides("lever_anomaly_input") == plain
    assert train.case_overrides("lever_denoising_silhouette") == {}  # the default
    assert train.case_overrides("filtered") == {}
    assert "--case" in _refused(capsys, train.case_overrides, "lever_nope")
    update = _load_script("benchmarks/bench_update.py")  # fp32 as the recipe, bf16
    layer, x = torch.nn.Linear(4, 2), torch.ones(3, 4)
    with update.precision("fp32"):
        assert layer(x).dtype == torch.float32
    with update.precision("bf16"):
        assert layer(x).dtype == torch.bfloat16
    read = lambda argv: parse(update.Options, argv)  # noqa: E731
    assert "--updates" in _refused(capsys, read, ["--updates", "0"])


def test_the_show_command_line(capsys):
    assert show.parse_args(["--head", "false"]).head is False
    assert show.parse_args(["--head"]).head is True
    assert show.parse_args([]).out == Path("runs/show")
    assert "--seed" in _refused(capsys, show.parse_args, ["--seed", "-1"])
    # the scene's own checks (in SceneConfig.__post_init__) exit the same way
    assert "distractors" in _refused(capsys, show.parse_args, ["--distractors", "99"])
    assert show.parse_args(["--table", "checker", "--noise-std", "2"]).noise_std == 2


def test_positionals_and_a_switch_before_them(capsys):
    """``--trust PATH``, the documented order, reads PATH as the checkpoint."""
    opts = convert_checkpoint.ConvertOptions
    assert parse(opts, ["--trust", "runs/x"]) == opts(Path("runs/x"), trust=True)
    assert parse(opts, ["runs/x", "--trust", "false"]).trust is False
    assert parse(opts, ["runs/x"]).trust is False
    err = _refused(capsys, convert_checkpoint.main, ["runs/x"])
    assert "without --trust" in err
    export = parse(policy_file.ExportOptions, ["runs/x/checkpoint", "policy.pt"])
    assert export.out == Path("policy.pt")
    read = lambda argv: parse(policy_file.ExportOptions, argv)  # noqa: E731
    assert "out" in _refused(capsys, read, ["runs/x/checkpoint"])


@dataclass(frozen=True)
class _Sweep:
    folder: Annotated[Path, POSITIONAL] = Path("runs")
    """Where."""
    rates: Annotated[
        tuple[Annotated[float, Range(0, 1, high_open=True)], ...], NON_EMPTY
    ] = (0.1,)
    """Rates in [0, 1)."""
    arms: tuple[Literal["a", "b"], ...] = ("a",)
    """Each a choice."""


def test_tuple_items_are_checked_against_their_range(capsys):
    assert parse(_Sweep, ["--rates", "0", "0.5"]).rates == (0.0, 0.5)
    assert parse(_Sweep, []).folder == Path("runs")
    read = lambda argv: parse(_Sweep, argv)  # noqa: E731
    assert "[0, 1), got 1.5" in _refused(capsys, read, ["--rates", "0.1", "1.5"])
    assert parse(_Sweep, ["--arms", "b", "a"]).arms == ("b", "a")
    assert "invalid choice: 'c'" in _refused(capsys, read, ["--arms", "a", "c"])


@dataclass
class _Schedule:
    end: Annotated[float, Range(0)] | None = 0.5
    """A value, or None."""
    steps: int | None = None
    """None: the run's length."""


def test_optional_options_read_none(capsys):
    """An option whose type admits None reads ``none`` (any case) as None, other
    words as its type, still checked against its range."""
    assert parse(_Schedule, ["--end", "none"]).end is None
    assert parse(_Schedule, ["--end", "None", "--steps", "7"]) == _Schedule(None, 7)
    assert parse(_Schedule, ["--steps", "none"]).steps is None
    read = lambda argv: parse(_Schedule, argv)  # noqa: E731
    assert "invalid float value: 'nil'" in _refused(capsys, read, ["--end", "nil"])
    assert "end must be" in _refused(capsys, read, ["--end", "-1"])

"""The cases of the noise ablation: each a name and the learner options it adds.

The paper's three reward cases (SIII-C: r_w, r_wf, r_s), the variants beyond it
(the literal filter of Algorithm 1, the paper's own configuration, the gray
detector, ...) and the controlled impulse study (``impulse<pct>[_run5]_<rule>``).
"""

from __future__ import annotations

from fixrl.config.learner import PAPER_LEARNER, PLAIN_COLOUR_DETECTOR


def as_options(values: dict) -> tuple[str, ...]:
    """Learner options as command-line words: ``{"batch_size": 16}`` ->
    ``("--batch-size", "16")``; None as ``none``, bools as ``true`` / ``false``."""
    words: list[str] = []
    for name, value in values.items():
        if value is None or isinstance(value, bool):
            text = str(value).lower()
        else:
            text = str(value)
        words += ["--" + name.replace("_", "-"), text]
    return tuple(words)


# the paper's detector (SII-C1a): gray input, plain autoencoders, refined KDE argmax,
# no background floor
PAPER_DETECTOR_VALUES = {
    "detector_input": "gray",
    "ae_occluders": 0.0,
    "detector_center": "kde",
    "detector_floor": False,
}
PAPER_DETECTOR = as_options(PAPER_DETECTOR_VALUES)
# the colour detector of 0.3.0 before the denoising autoencoders and the silhouette
# centre became the default: plain autoencoders, the blob's centroid
DETECTOR_030 = as_options(PLAIN_COLOUR_DETECTOR)
# the literal rule of Algorithm 1: one Gaussian GP on the whole ||Delta q||
PAPER_FILTER = ("--filter-per-camera", "false", "--gp-likelihood", "gaussian")
# case -> learner options; the first three are the paper's r_w, r_wf and r_s
REWARD_CASES = {
    "noisy": ("--reward", "noisy"),
    "filtered": ("--reward", "filtered"),
    "supervised": ("--reward", "supervised"),
    "paper_filter": ("--reward", "filtered", *PAPER_FILTER),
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
    # the paper's own configuration: its learner (Table I), its detector, Algorithm
    # 1's literal filter (one Gaussian GP, RBF kernel, on the whole ||Delta q||),
    # BatchNorm, two trunks
    "paper": (
        "--reward",
        "filtered",
        *as_options({**PAPER_LEARNER, **PAPER_DETECTOR_VALUES}),
        *PAPER_FILTER,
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


def impulse_cases() -> dict[str, tuple[str, ...]]:
    """Every case of the controlled study: each rule at each rate, isolated, and
    persistent at the non-zero rates."""
    return {
        impulse_name(rule, rate, run): impulse_case(reward, rate, run, two_step)
        for rate in IMPULSE_RATES
        for run in ((1, PERSISTENT_RUN) if rate else (1,))
        for rule, (reward, two_step) in IMPULSE_RULES.items()
    }


# TD3's three changes (twin heads, target-policy smoothing, a delayed actor)
TD3 = ("--twin-critics", "true", "--target-noise", "0.01", "--actor-update-every", "2")
# each camera's reward 1 - 2 (d / d_max)^0.5: steeper near fixation
SQRT_REWARD = ("--reward-exponent", "0.5")
# SB3's warm-up: uniform actions over the first 1,000 steps, updates from 1,000
WARMUP = ("--random-steps", "1000", "--learning-starts", "1000")
# both learning rates to a tenth over the run, the exploration noise from 0.02 to
# 0.005 rad over 150,000 steps (the paper's budget)
ANNEAL = (
    "--lr-end-factor",
    "0.1",
    "--exploration-std-end",
    "0.005",
    "--exploration-decay-steps",
    "150000",
)
COMBINED = (
    "--reward",
    "filtered",
    *WARMUP,
    "--policy-normalize",
    "true",
    "--batch-size",
    "32",
    *ANNEAL,
    "--exploration-std",
    "0.05",
    "--policy-input",
    "gray",  # the paper's gray images: the 0.3.0 default before the error maps
    *DETECTOR_030,
)
OBJECT_SCALES = ("--object-scales", "0.5", "1", "1.5")
LEVER_CASES = {
    "lever_actor_lr": ("--reward", "filtered", "--actor-lr", "1e-3"),
    "lever_noise_decay": (
        "--reward",
        "filtered",
        "--exploration-std-end",
        "0.005",
        "--exploration-decay-steps",
        "20000",
    ),
    "lever_keypoints": ("--reward", "filtered", "--trunk", "keypoints"),
    "lever_batch64": ("--reward", "filtered", "--batch-size", "64"),
    "lever_nstep3": ("--reward", "filtered", "--n-step", "3"),
    "lever_utd2": ("--reward", "filtered", "--updates-per-step", "2"),
    "lever_input100": (
        "--reward",
        "filtered",
        "--policy-input",
        "gray",  # the error maps have the detector's size
        "--policy-image-size",
        "100",
    ),
    "lever_lr_decay": ("--reward", "filtered", "--lr-end-factor", "0.1"),
    "lever_rgb_input": ("--reward", "filtered", "--policy-input", "rgb"),
    "lever_rgb_augment": (
        "--reward",
        "filtered",
        "--policy-input",
        "rgb",
        "--policy-color-augment",
        "true",
    ),
    "lever_normalize": ("--reward", "filtered", "--policy-normalize", "true"),
    "lever_fovea": ("--reward", "filtered", "--policy-input", "fovea"),
    "lever_sqrt_reward": ("--reward", "filtered", *SQRT_REWARD),
    "lever_td3": ("--reward", "filtered", *TD3),
    # the steeper reward with TD3's changes: the critic still misranks the last
    # pixels under the steeper reward alone (docs/results/precision/)
    "lever_sqrt_td3": ("--reward", "filtered", *SQRT_REWARD, *TD3),
    # beside SB3's SAC, the warm-up and the standardised images closed most of the
    # gap at 10,000 supervised steps (docs/gymnasium.md)
    "lever_warmup": ("--reward", "filtered", *WARMUP),
    "lever_warmup_normalize": (
        "--reward",
        "filtered",
        *WARMUP,
        "--policy-normalize",
        "true",
    ),
    # for the full budget: the same, with both learning rates and the exploration
    # noise annealed over the 150,000 steps, for the last pixels of the fixation;
    # N_b = 16 and the noise from 0.02 rad, so that beside the 0.3.0 default it
    # tells what those two carry
    "lever_anneal": (
        "--reward",
        "filtered",
        *WARMUP,
        "--policy-normalize",
        "true",
        *ANNEAL,
        "--batch-size",
        "16",
        "--exploration-std",
        "0.02",
    ),
    # the 10,000-step supervised screens' winners together (docs/gymnasium.md): the
    # warm-up, standardised images, N_b = 32 and a wider noise at first, annealed
    "lever_combined": COMBINED,
    # every training object also at half and 1.5 times its size (docs/learner.md)
    "lever_object_scales": ("--reward", "filtered", *OBJECT_SCALES),
    "lever_combined_scales": (*COMBINED, *OBJECT_SCALES),
    # pi reads the detector's error maps, alone or after the gray images: the
    # evaluation-only objects' sizes and the small sphere fail pi, not the
    # detector (docs/results/detection/eval_set/)
    # the 0.3.0 default before the denoising detector (docs/results/table2_anomaly/)
    "lever_anomaly_input": (
        "--reward",
        "filtered",
        "--policy-input",
        "anomaly",
        *DETECTOR_030,
    ),
    "lever_gray_anomaly_input": (
        "--reward",
        "filtered",
        "--policy-input",
        "gray_anomaly",
    ),
    # the detector's centre from the object's silhouette, not its colour contrast
    # (docs/results/detection/silhouette/): the weak reward's biases, e.g. the white
    # sphere's and the yellow cylinder's, bound the filtered policy's precision
    "lever_silhouette": (
        "--reward",
        "filtered",
        "--detector-center",
        "silhouette",
        "--ae-occluders",
        "0",
    ),
    # the denoising autoencoders (fixrl.pretrain.occluders): pretrained to give the
    # empty table back through a random occluder, they keep a large object from
    # degrading the whole view's error (docs/results/detection/denoising/)
    "lever_denoising": (
        "--reward",
        "filtered",
        "--ae-occluders",
        "0.5",
        "--detector-center",
        "blob",
    ),
    # both: the detector that meets the detection study's targets on the most
    # objects (docs/results/detection/denoising/); the default since 0.3.0
    "lever_denoising_silhouette": (
        "--reward",
        "filtered",
        "--ae-occluders",
        "0.5",
        "--detector-center",
        "silhouette",
    ),
    # a wall-time lever: the cameras render 100 x 100 frames, not 200 x 200. The
    # detector and pi read 50 x 50 images either way, e_p stays in the 200 x 200
    # frame, and reading the pixels back is the collector's largest cost (its own
    # autoencoders: the render size is part of the scene's hash)
    "lever_render100": ("--reward", "filtered", "--image-size", "100"),
}
"""Beyond the paper: the default (filtered) learner with one lever of the learner
changed, for screening on a reduced budget (``--preset levers``): pi's learning rate
10x, the exploration noise decayed to a quarter over 20,000 steps, the keypoint
trunk, N_b = 64, 3-step returns, two updates per env step, 100 x 100 policy
images, colour policy images (also with their channels permuted at random per
transition), both learning rates decayed to a tenth over the
run, pi's and Q's images standardised one by one, a 50 px fovea beside each
camera's whole frame, each camera's reward 1 - 2 (d / d_max)^0.5 (steeper near
fixation), TD3's three changes (twin heads, target noise 0.01 rad: half the
exploration noise, a delayed actor d = 2), the last two together, SB3's warm-up
(uniform actions over the first 1,000 steps, the updates from 1,000), the warm-up
with standardised images, and those two with both learning rates and the exploration
noise annealed over 150,000 steps at N_b = 16 from 0.02 rad (a lever for the full
budget), the last with N_b = 32 and the noise decayed from 0.05 rad instead (the
default since 0.3.0), every training object
also at half and 1.5 times its size, and that with the last, and pi reading each
camera's error map of the detector (alone, or after its gray image), and the
cameras rendering 100 x 100 frames (a wall-time lever)."""
FULL_BUDGET_LEVERS = ("lever_anneal", "lever_combined", "lever_combined_scales")
"""Levers whose schedules span 150,000 steps: run with ``--cases``, not screened."""
IN_DEFAULT_LEVERS = (
    "lever_lr_decay",
    "lever_normalize",
    "lever_warmup",
    "lever_warmup_normalize",
    "lever_denoising_silhouette",
)
"""Levers that the default learner holds since 0.3.0: the same options as the
``filtered`` case (tested). Their screens ran on the learner before 0.3.0 (before
the error maps, for ``lever_anomaly_input``'s; before the denoising detector, for
``lever_denoising_silhouette``'s), whose values every run's ``config.json`` records
(docs/results/levers/, docs/results/levers_030/). ``lever_combined`` is those
levers on the paper's gray images with the plain colour detector: the 0.3.0 default
before the error maps (docs/results/table2_combined/)."""
FORMER_DEFAULTS = ("lever_anomaly_input",)
"""Cases that hold an earlier default of 0.3.0 (the error maps on the plain colour
detector, docs/results/table2_anomaly/): run with ``--cases``, not screened."""
LEVER_SCREEN = (
    "filtered",
    *(
        c
        for c in LEVER_CASES
        if c not in (*FULL_BUDGET_LEVERS, *IN_DEFAULT_LEVERS, *FORMER_DEFAULTS)
    ),
)
"""The cases of ``--preset levers``: the default beside each lever but those of the
full budget."""


CASES = {**REWARD_CASES, **impulse_cases(), **LEVER_CASES}
"""Every case the sweep knows: its name -> the learner options it adds."""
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

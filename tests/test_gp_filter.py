"""DetectionChange + GPOutlierFilter (SII-C3, Algorithm 1 lines 3, 11, 16)."""

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.transforms.detection_change import DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter

N_GP = 1000  # the paper's N_gp for the detection test (a fit takes ~1-2 s)
N_SMALL = 200  # a small N_gp for the bookkeeping tests
PX_PER_RAD = 190.0  # about the focal length of the 200 x 200 cameras


def synthetic_stream(n: int, *, seed: int = 0, impulse_rate: float = 0.03):
    """(||dq||, Delta Det (n, 2), planted impulses): Delta Det ~ k ||dq|| + noise."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, generator=g) * 0.17
    y = PX_PER_RAD * x[:, None] + torch.randn(n, 2, generator=g) * 1.5
    impulse = torch.rand(n, generator=g) < impulse_rate
    cam = torch.randint(0, 2, (n,), generator=g)
    jump = 25 + 60 * torch.rand(n, generator=g)
    y[impulse, cam[impulse]] += jump[impulse]
    return x, y, impulse


def as_transitions(x, y) -> TensorDict:
    nxt = TensorDict(
        {keys.DETECTION_CHANGE_PX: y, keys.JOINT_STEP_NORM: x[:, None]},
        batch_size=[x.shape[0]],
    )
    return TensorDict({"next": nxt}, batch_size=[x.shape[0]])


def counting_filter(n_gp: int = N_GP, **kwargs) -> GPOutlierFilter:
    filt = GPOutlierFilter(n_gp=n_gp, **kwargs)
    filt.fit_calls = 0
    fit = filt.fit

    def counted():
        filt.fit_calls += 1
        fit()

    filt.fit = counted
    return filt


def decide(filt, x, y, chunk: int = 37) -> torch.Tensor:
    """Stream in uneven chunks, as a collector would; (n,) bool decisions."""
    out = [
        filt(as_transitions(x[i : i + chunk], y[i : i + chunk]))["next", keys.INLIER]
        for i in range(0, x.shape[0], chunk)
    ]
    return torch.cat(out).squeeze(-1)


@pytest.fixture(scope="module")
def fitted_run():
    x, y, impulse = synthetic_stream(2 * N_GP)
    filt = counting_filter()
    return filt, x, y, impulse, decide(filt, x, y, chunk=137)


def test_planted_impulses_removed_ordinary_kept(fitted_run):
    """After N_gp, planted impulses are removed (recall, precision), the rest kept."""
    _, _, _, impulse, keep = fitted_run
    removed, true = ~keep[N_GP:], impulse[N_GP:]
    recall = (removed & true).sum() / true.sum()
    precision = (removed & true).sum() / removed.sum()
    assert recall >= 0.95 and precision >= 0.9, (recall, precision)
    assert keep[N_GP:][~true].float().mean() > 0.99


def test_everything_kept_before_n_gp_and_fit_once(fitted_run):
    """Alg. 1 l. 3: t < N_gp keeps all (impulses too); l. 16: exactly one fit."""
    filt, _, _, impulse, keep = fitted_run
    assert keep[:N_GP].all() and impulse[:N_GP].any()
    assert filt.fit_calls == 1 and int(filt.n_fits) == 1 and bool(filt.fitted)
    assert int(filt.n_seen) == 2 * N_GP and int(filt.n_flagged) == int((~keep).sum())


def test_fit_happens_at_exactly_n_gp():
    """Not fitted after N_gp - 1 transitions, fitted right after the N_gp-th."""
    x, y, _ = synthetic_stream(N_SMALL)
    filt = counting_filter(N_SMALL)
    decide(filt, x[:-1], y[:-1])
    assert not bool(filt.fitted) and filt.fit_calls == 0
    decide(filt, x[-1:], y[-1:])
    assert bool(filt.fitted) and filt.fit_calls == 1


def test_state_dict_round_trip_same_decisions(fitted_run):
    """A new instance loaded from state_dict decides the same, without fitting."""
    filt, *_ = fitted_run
    x, y, _ = synthetic_stream(300, seed=1)
    clone = counting_filter()
    clone.load_state_dict(filt.state_dict())
    assert torch.equal(decide(clone, x, y), decide(filt, x, y))
    assert clone.fit_calls == 0 and int(clone.n_seen) == int(filt.n_seen)


def test_refit_every_and_disabled_pass_through():
    """refit_every refits on schedule; enabled=False keeps all but counts flags."""
    x, y, impulse = synthetic_stream(2 * N_SMALL + 10)
    filt = counting_filter(N_SMALL, refit_every=N_SMALL // 2, enabled=False)
    keep = decide(filt, x, y)
    assert keep.all() and int(filt.n_flagged) >= int(impulse[N_SMALL:].sum()) // 2
    assert filt.fit_calls == 3  # at N_SMALL, 1.5 N_SMALL and 2 N_SMALL


def test_trimming_recovers_from_impulses_in_the_training_set():
    """trim_iterations=1 (beyond the paper): fit, drop flagged rows, refit."""
    x, y, impulse = synthetic_stream(N_SMALL + 1000)
    filt = GPOutlierFilter(n_gp=N_SMALL, trim_iterations=1)
    removed, true = ~decide(filt, x, y)[N_SMALL:], impulse[N_SMALL:]
    assert (removed & true).sum() / removed.sum() >= 0.9
    assert (removed & true).sum() / true.sum() >= 0.95
    assert float(filt.noise.max()) < 10.0  # px^2: the impulses are out of the fit


def test_nan_detection_rejected_and_batch_shape_kept(fitted_run):
    """A NaN Delta Det is an outlier once fitted; (B, T) batches keep their shape."""
    filt, *_ = fitted_run
    x, y, _ = synthetic_stream(6, seed=2)
    y[0, 1] = float("nan")
    td = as_transitions(x, y).reshape(2, 3)
    inlier = filt(td)["next", keys.INLIER]
    assert inlier.shape == (2, 3, 1) and not bool(inlier[0, 0])


def test_bad_hyperparameters_name_the_value():
    """Errors name the bad value."""
    with pytest.raises(ValueError, match="threshold_px"):
        GPOutlierFilter(threshold_px=0.0)
    with pytest.raises(ValueError, match="student"):
        GPOutlierFilter(likelihood="student")


class TruthAsDetection(Transform):
    """Test-only: detections = true projections + small noise (no autoencoder)."""

    def __init__(self):
        super().__init__()
        self.gen = torch.Generator().manual_seed(0)

    def _detect(self, td: TensorDictBase) -> TensorDictBase:
        for src, dst in (
            (keys.PROJECTION_LEFT, keys.DETECTION_LEFT),
            (keys.PROJECTION_RIGHT, keys.DETECTION_RIGHT),
        ):
            uv = td.get(src)
            td.set(dst, uv + 0.5 * torch.randn(uv.shape, generator=self.gen))
        return td

    def _call(self, next_tensordict):
        return self._detect(next_tensordict)

    def _reset(self, tensordict, tensordict_reset):
        return self._detect(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        for k in (keys.DETECTION_LEFT, keys.DETECTION_RIGHT):
            observation_spec[k] = Unbounded((2,), device=observation_spec.device)
        return observation_spec


def test_in_transformed_env_over_stereo_fixation():
    """In a TransformedEnv over StereoFixationEnv: specs hold, keys are right."""
    base = StereoFixationEnv(seed=0, image_size=32, max_steps=5)
    env = TransformedEnv(
        base,
        Compose(
            TruthAsDetection(),
            DetectionChange(),
            GPOutlierFilter(n_gp=12, iterations=20),
        ),
    )
    try:
        check_env_specs(env, seed=0)
        seen = int(env.transform[-1].n_seen)  # check_env_specs' own steps count
        roll = env.rollout(20, break_when_any_done=False)
        nxt = roll["next"]
        change = (nxt[keys.DETECTION_LEFT] - roll[keys.DETECTION_LEFT]).norm(dim=-1)
        torch.testing.assert_close(nxt[keys.DETECTION_CHANGE_PX][:, 0], change)
        step = (nxt[keys.JOINTS] - roll[keys.JOINTS]).norm(dim=-1, keepdim=True)
        torch.testing.assert_close(nxt[keys.JOINT_STEP_NORM], step)
        assert nxt[keys.INLIER].shape == (20, 1) and nxt[keys.INLIER][: 12 - seen].all()
        assert bool(env.transform[-1].fitted)
    finally:
        env.close()


def test_jumps_are_the_per_camera_test_and_none_before_the_fit(fitted_run):
    """jumps(): False everywhere before the fit; after it, per camera, the
    transitions outside th of f, without counting or recording them."""
    filt, x, y, _, _ = fitted_run
    td = as_transitions(x, y)["next"]
    seen = int(filt.n_seen)
    jumps = filt.jumps(td)
    assert jumps.shape == (x.shape[0], filt.n_cameras) and int(filt.n_seen) == seen
    step = x[:, None].float().expand(-1, filt.n_cameras)
    assert torch.equal(jumps, ~filt.within(y.float(), step))
    assert jumps.any() and not jumps.all()
    fresh = GPOutlierFilter(n_gp=N_GP)
    assert not fresh.jumps(td).any()

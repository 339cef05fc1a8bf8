"""Tests of the learner's pieces: inverting gradients, target update, eval stats."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.modules import ValueOperator
from torchrl.objectives import DDPGLoss

from fixrl.ddpg.loss import TrunkSharingDDPGLoss
from fixrl.ddpg.target_update import HardUpdateEvery
from fixrl.evaluation.episodes import (
    error_cdf,
    fixation_stats,
    per_object_stats,
)
from fixrl.models.actor_critic import (
    FixationActor,
    FixationCritic,
    NetConfig,
    standardize,
)
from fixrl.models.inverting_gradients import (
    InvertingGradients,
    inverting_gradient_scale,
)
from fixrl.training.learning_curve import steps_to_reach

LOW, HIGH = -0.1, 0.1


def _inverted(action: float, loss_grad: float) -> float:
    a = torch.tensor([action], requires_grad=True)
    out = InvertingGradients(LOW, HIGH)(a)
    (out * loss_grad).sum().backward()
    return float(a.grad)


@pytest.mark.parametrize("action", [-0.08, -0.02, 0.0, 0.05, 0.09])
@pytest.mark.parametrize("loss_grad", [-1.5, 0.7])
def test_inverting_gradients_inside_bounds(action, loss_grad):
    """Inside the bounds the gradient scales with the distance to the bound ahead."""
    dq_dp = -loss_grad  # the critic's gradient; the loss is -Q
    width = HIGH - LOW
    scale = (HIGH - action) / width if dq_dp > 0 else (action - LOW) / width
    assert _inverted(action, loss_grad) == pytest.approx(loss_grad * scale, rel=1e-5)
    assert np.sign(_inverted(action, loss_grad)) == np.sign(loss_grad)


def test_inverting_gradients_at_and_beyond_bounds():
    """At a bound the push outwards vanishes; beyond it the gradient is inverted."""
    assert _inverted(HIGH, -1.0) == pytest.approx(0.0, abs=1e-7)
    assert _inverted(LOW, 1.0) == pytest.approx(0.0, abs=1e-7)
    assert _inverted(0.15, -1.0) > 0  # beyond high, still pushed up: reversed
    assert _inverted(-0.15, 1.0) < 0
    # a push back inside keeps its sign and grows with the excess
    assert _inverted(0.15, 1.0) == pytest.approx(1.25, rel=1e-5)


def test_inverting_gradient_forward_is_identity():
    """The layer does not change actions in the forward pass."""
    a = torch.randn(5, 3)
    assert torch.equal(InvertingGradients(LOW, HIGH)(a), a)
    assert torch.equal(
        inverting_gradient_scale(a, torch.zeros_like(a), LOW, HIGH), torch.zeros_like(a)
    )


def _loss(update_every: int):
    keys_in = ["gray_left", "gray_right", "joints"]
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16)
    actor = TensorDictModule(
        FixationActor(0.1, net), in_keys=keys_in, out_keys=["action"]
    )
    critic = ValueOperator(FixationCritic(0.1, net), in_keys=[*keys_in, "action"])
    loss = DDPGLoss(actor, critic, delay_actor=False, delay_value=True)
    return loss, HardUpdateEvery(loss, every=update_every)


def test_loss_has_a_target_for_q_only():
    """DDPGLoss keeps target parameters for Q_phi but none distinct for pi_theta."""
    loss, _ = _loss(3)
    assert loss.delay_value and not loss.delay_actor
    target_q = loss.target_value_network_params.flatten_keys()
    q = loss.value_network_params.flatten_keys()
    assert set(target_q.keys()) == set(q.keys())
    assert all(not v.requires_grad for v in target_q.values())
    pairs = zip(target_q.values(), q.values(), strict=True)
    assert all(t.data_ptr() != s.data_ptr() for t, s in pairs)


def test_hard_update_copies_every_k_steps_with_batchnorm_buffers():
    """Q_T equals Q_phi right after every K-th step and only then, BN statistics too."""
    loss, updater = _loss(3)
    src = loss.value_network_params.flatten_keys()
    tgt = loss.target_value_network_params.flatten_keys()
    mean_key = next(k for k in src.keys() if k.endswith("running_mean"))
    weight_key = next(
        k for k in src.keys() if k.endswith("weight") and src[k].requires_grad
    )
    copied = []
    for _ in range(1, 10):
        with torch.no_grad():
            src[weight_key].add_(1.0)
            src[mean_key].add_(1.0)
        updater.step()
        copied.append(bool(torch.equal(src[weight_key], tgt[weight_key])))
        if copied[-1]:
            assert torch.equal(src[mean_key], tgt[mean_key])
    assert copied == [s % 3 == 0 for s in range(1, 10)]
    assert updater.n_copies == 3


def test_evaluation_statistics_match_numpy():
    """Table II statistics equal NumPy's on a known list."""
    errors = [1.0, 2.0, 4.0, 8.0, 16.0]
    stats = fixation_stats(errors)
    assert stats["mean"] == pytest.approx(np.mean(errors))
    assert stats["median"] == pytest.approx(np.median(errors))
    assert stats["std"] == pytest.approx(np.std(errors))
    with pytest.raises(ValueError, match="at least one"):
        fixation_stats([])


def test_cdf_is_monotone_and_ends_at_100():
    """Fig. 9's CDF is non-decreasing in both axes and ends at 100 %."""
    x, pct = error_cdf(np.random.default_rng(0).exponential(5.0, 300))
    assert np.all(np.diff(x) >= 0) and np.all(np.diff(pct) > 0)
    assert pct[-1] == pytest.approx(100.0)


def test_steps_to_reach_threshold():
    """The learning-speed statistic finds the first step the smoothed curve crosses."""
    steps = np.arange(1000)
    errors = np.where(steps < 500, 50.0, 2.0)
    reached = steps_to_reach(steps, errors, 10.0, alpha=0.05)
    assert 500 < reached < 600
    assert steps_to_reach(steps, np.full(1000, 50.0), 10.0) is None


def test_per_object_statistics_split_by_name():
    """Per-object Table II rows group the episodes by their object's name."""
    stats = per_object_stats([1.0, 3.0, 10.0, 30.0], ["a", "a", "b", "b"])
    assert stats["a"]["mean"] == pytest.approx(2.0)
    assert stats["b"]["median"] == pytest.approx(20.0)
    assert stats["a"]["n"] == stats["b"]["n"] == 2


def _transitions(n: int = 8, size: int = 16) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "gray_left": torch.rand(n, 1, size, size, generator=g),
            "gray_right": torch.rand(n, 1, size, size, generator=g),
            "joints": torch.rand(n, 3, generator=g),
            "action": torch.rand(n, 3, generator=g) * 0.2 - 0.1,
            ("next", "gray_left"): torch.rand(n, 1, size, size, generator=g),
            ("next", "gray_right"): torch.rand(n, 1, size, size, generator=g),
            ("next", "joints"): torch.rand(n, 3, generator=g),
            ("next", "reward"): torch.rand(n, 1, generator=g),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            # one terminal transition: eq. 3 must not bootstrap through it
            ("next", "terminated"): torch.arange(n).reshape(n, 1) == 0,
        },
        batch_size=[n],
    )


def _losses_and_grads(loss_class, shared: bool, batch_norm: str, n_step=False):
    torch.manual_seed(0)
    keys_in = ["gray_left", "gray_right", "joints"]
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16, batch_norm=batch_norm)
    critic_net = FixationCritic(0.1, net)
    actor_net = FixationActor(0.1, net, trunk=critic_net.trunk if shared else None)
    actor = TensorDictModule(actor_net, in_keys=keys_in, out_keys=["action"])
    critic = ValueOperator(critic_net, in_keys=[*keys_in, "action"])
    loss = loss_class(actor, critic, delay_actor=False, delay_value=True)
    loss.make_value_estimator(gamma=0.5)
    with torch.no_grad():  # a target that differs from Q_phi
        for p in loss.target_value_network_params.values(True, True):
            if p.is_floating_point():
                p.add_(0.01 * torch.randn_like(p))
    batch = _transitions()
    if n_step:  # n-step transitions: TorchRL's TD0 reads gamma ** steps_to_next_obs
        batch.set("steps_to_next_obs", (torch.arange(8) % 3 + 1.0).reshape(8, 1))
    out = loss(batch)
    grads = {}
    for name in ("loss_value", "loss_actor"):
        for p in (*critic_net.parameters(), *actor_net.parameters()):
            p.grad = None
        out[name].backward(retain_graph=True)
        grads[name] = [
            torch.zeros_like(p) if p.grad is None else p.grad.clone()
            for p in (*critic_net.parameters(), *actor_net.head.parameters())
        ]
    return out, grads


@pytest.mark.parametrize(("shared", "batch_norm"), [(True, "none"), (False, "all")])
def test_trunk_sharing_loss_equals_ddpg_loss(shared, batch_norm):
    """One trunk pass gives DDPGLoss's losses, targets and the gradient of each loss
    on every parameter (the critic's untouched by the actor loss)."""
    ref, ref_grads = _losses_and_grads(DDPGLoss, shared, batch_norm)
    out, grads = _losses_and_grads(TrunkSharingDDPGLoss, shared, batch_norm)
    for key in ("loss_value", "loss_actor", "pred_value", "target_value"):
        torch.testing.assert_close(out[key], ref[key], rtol=1e-5, atol=1e-6)
    for name in grads:
        for g, g_ref in zip(grads[name], ref_grads[name], strict=True):
            torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-6)
    n_critic = len(list(_critic_params(shared, batch_norm)))
    assert all(not g.any() for g in grads["loss_actor"][:n_critic])


def test_trunk_sharing_loss_discounts_n_step_transitions_as_torchrl():
    """With steps_to_next_obs k in the batch, eq. 3's target is r + gamma^k Q_T, as
    TorchRL's DDPGLoss (TD0 estimator) computes it."""
    ref, _ = _losses_and_grads(DDPGLoss, True, "none", n_step=True)
    out, _ = _losses_and_grads(TrunkSharingDDPGLoss, True, "none", n_step=True)
    one, _ = _losses_and_grads(TrunkSharingDDPGLoss, True, "none")
    torch.testing.assert_close(out["target_value"], ref["target_value"])
    assert not torch.allclose(out["target_value"], one["target_value"])


def _critic_params(shared, batch_norm):
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16, batch_norm=batch_norm)
    return FixationCritic(0.1, net).parameters()


def test_trunk_sharing_loss_refuses_other_networks():
    actor = TensorDictModule(torch.nn.Linear(3, 3), in_keys=["joints"], out_keys=["a"])
    critic = ValueOperator(torch.nn.Linear(6, 1), in_keys=["joints", "a"])
    with pytest.raises(TypeError, match="lacks"):
        TrunkSharingDDPGLoss(actor, critic)


def test_shared_trunk_gets_only_the_critic_gradient():
    """With pi reading Q's trunk, the actor loss reaches pi's head and not the trunk;
    the critic loss trains the trunk, which then moves the actor's features too."""
    keys_in = ["gray_left", "gray_right", "joints"]
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16)
    critic_net = FixationCritic(0.1, net)
    actor_net = FixationActor(0.1, net, trunk=critic_net.trunk)
    assert actor_net.trunk is critic_net.trunk
    actor = TensorDictModule(actor_net, in_keys=keys_in, out_keys=["action"])
    critic = ValueOperator(critic_net, in_keys=[*keys_in, "action"])
    loss = DDPGLoss(actor, critic, delay_actor=False, delay_value=True)
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {
            "gray_left": torch.rand(8, 1, 16, 16, generator=g),
            "gray_right": torch.rand(8, 1, 16, 16, generator=g),
            "joints": torch.rand(8, 3, generator=g),
            "action": torch.rand(8, 3, generator=g) * 0.2 - 0.1,
            ("next", "gray_left"): torch.rand(8, 1, 16, 16, generator=g),
            ("next", "gray_right"): torch.rand(8, 1, 16, 16, generator=g),
            ("next", "joints"): torch.rand(8, 3, generator=g),
            ("next", "reward"): torch.rand(8, 1, generator=g),
            ("next", "done"): torch.zeros(8, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool),
        },
        batch_size=[8],
    )
    trunk = list(critic_net.trunk.parameters())
    out = loss(td)
    out["loss_actor"].backward(retain_graph=True)
    assert all(p.grad is None or not p.grad.any() for p in trunk)
    assert actor_net.head[0].weight.grad.abs().sum() > 0
    out["loss_value"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in trunk)


@pytest.mark.parametrize(
    ("batch_norm", "n_2d", "n_1d"), [("all", 2, 1), ("head", 0, 1), ("none", 0, 0)]
)
def test_batch_norm_placement(batch_norm, n_2d, n_1d):
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16, batch_norm=batch_norm)
    for model in (FixationActor(0.1, net), FixationCritic(0.1, net)):
        kinds = [type(m) for m in model.modules()]
        assert kinds.count(torch.nn.BatchNorm2d) == n_2d
        assert kinds.count(torch.nn.BatchNorm1d) == n_1d


def test_batch_norm_choice_is_checked():
    with pytest.raises(ValueError, match="batch_norm must be one of"):
        NetConfig(batch_norm="conv")


def test_spatial_softmax_returns_the_coordinates_of_a_blob():
    """A sharp Gaussian blob at a known pixel gives its (x, y) in [-1, 1]; two
    channels, two blobs."""
    from fixrl.models.keypoints import SpatialSoftmax

    h, w = 25, 40
    rows, cols = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    maps = torch.stack(
        [
            -((rows - r) ** 2 + (cols - c) ** 2).float() / 2.0
            for r, c in ((5, 30), (20, 4))
        ]
    )[None]  # (1, 2, H, W): log-blobs, so the softmax is the blob itself
    xy = SpatialSoftmax()(maps).reshape(2, 2)
    expected = torch.tensor([[30 / (w - 1), 5 / (h - 1)], [4 / (w - 1), 20 / (h - 1)]])
    torch.testing.assert_close(xy, 2 * expected - 1, atol=1e-3, rtol=0)


def test_keypoint_trunk_serves_the_actor_and_critic():
    """--trunk keypoints: 4 coordinates per keypoint (x, y per camera); the actor
    and critic run on it and the shared trunk still gets no actor gradient."""
    from fixrl.models.keypoints import KeypointTrunk

    net = NetConfig(image_size=16, channels=(4, 6), hidden=16, trunk="keypoints")
    critic = FixationCritic(0.1, net)
    actor = FixationActor(0.1, net, trunk=critic.trunk)
    assert isinstance(critic.trunk, KeypointTrunk) and critic.trunk.out_features == 24
    left, right = torch.rand(5, 1, 16, 16), torch.rand(5, 1, 16, 16)
    joints = torch.rand(5, 3)
    action = actor(left, right, joints)
    assert action.shape == (5, 3) and critic(left, right, joints, action).shape == (
        5,
        1,
    )
    action.sum().backward()
    assert all(p.grad is None for p in critic.trunk.parameters())
    with pytest.raises(ValueError, match="trunk must be one of"):
        NetConfig(trunk="resnet")


@pytest.mark.parametrize("trunk", ["conv", "keypoints"])
def test_standardized_trunk_does_not_see_a_change_of_brightness(trunk):
    """--policy-normalize: each camera's image is standardised before the trunk, so
    pi's action and Q's value are the same after I -> a I + b (a > 0, another a and
    b per camera); without it they change. A constant image gives finite values."""
    torch.manual_seed(0)
    kinds = {}
    for normalize in (True, False):
        net = NetConfig(
            image_size=16,
            channels=(4, 4),
            hidden=16,
            batch_norm="none",
            trunk=trunk,
            normalize=normalize,
        )
        critic = FixationCritic(0.1, net)
        actor = FixationActor(0.1, net, trunk=critic.trunk)
        left, right = torch.rand(4, 1, 16, 16), torch.rand(4, 1, 16, 16)
        joints = torch.rand(4, 3)
        with torch.no_grad():
            before = actor(left, right, joints), critic(left, right, joints, 0 * joints)
            dim = 0.6 * left + 0.05, 0.4 * right - 0.1
            after = actor(*dim, joints), critic(*dim, joints, 0 * joints)
            flat = actor(torch.full_like(left, 0.3), right, joints)
        kinds[normalize] = [
            torch.allclose(b, a, rtol=1e-3, atol=1e-9)
            for b, a in zip(before, after, strict=True)
        ]
        assert torch.isfinite(flat).all()
    assert kinds == {True: [True, True], False: [False, False]}


def test_standardize_equals_torch_variance_in_values_and_gradients():
    """``standardize``'s hand-written two-pass variance gives torch.var's
    (population) standardisation, and the same gradient, per image over C x H x W."""
    torch.manual_seed(0)
    image = (3 * torch.rand(5, 2, 1, 20, 20) + 1).requires_grad_()
    weights = torch.randn(5, 2, 1, 20, 20)
    reference = image.detach().clone().requires_grad_()
    dims = (-3, -2, -1)
    mean = reference.mean(dim=dims, keepdim=True)
    var = reference.var(dim=dims, keepdim=True, unbiased=False)
    expected = (reference - mean) * torch.rsqrt(var + 1e-6)
    out = standardize(image)
    (out * weights).sum().backward()
    (expected * weights).sum().backward()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(image.grad, reference.grad, rtol=1e-4, atol=1e-6)
    per_image = out.detach().flatten(2)
    torch.testing.assert_close(per_image.mean(-1), torch.zeros(5, 2), atol=1e-5, rtol=0)
    torch.testing.assert_close(per_image.std(-1, unbiased=False), torch.ones(5, 2))


# -- TD3's changes (beyond the paper) --------------------------------------------


def _td3_loss(shared: bool, target_noise: float = 0.0):
    torch.manual_seed(0)
    keys_in = ["gray_left", "gray_right", "joints"]
    net = NetConfig(image_size=16, channels=(4, 4), hidden=16, batch_norm="none")
    critic_net = FixationCritic(0.1, net, twin=True)
    actor_net = FixationActor(0.1, net, trunk=critic_net.trunk if shared else None)
    actor = TensorDictModule(actor_net, in_keys=keys_in, out_keys=["action"])
    critic = ValueOperator(critic_net, in_keys=[*keys_in, "action"])
    loss = TrunkSharingDDPGLoss(
        actor, critic, delay_actor=False, delay_value=True, target_noise=target_noise
    )
    loss.make_value_estimator(gamma=0.5)
    with torch.no_grad():  # a target that differs from Q_phi
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.05 * torch.randn_like(p))
    return loss, critic_net, actor_net


def _hand_target(loss, critic_net, actor_net, batch, noise=None):
    """y = r + gamma (1 - terminated) min_h Q_T,h(s', pi(s') + noise), by hand: the
    target parameters loaded into a copy of the critic."""
    import copy

    target_critic = copy.deepcopy(critic_net)
    params = loss.target_value_network_params.get("module").flatten_keys(".")
    target_critic.load_state_dict(dict(params.items()), strict=True)
    nxt = batch["next"]
    obs = (nxt["gray_left"], nxt["gray_right"], nxt["joints"])
    with torch.no_grad():
        if actor_net.shared_trunk:  # pi reads the online trunk's features of s'
            features = critic_net.trunk(obs[0], obs[1])
        else:
            features = actor_net.trunk(obs[0], obs[1])
        action = actor_net.act(features, obs[2])
        if noise is not None:
            action = (action + noise).clamp(-0.1, 0.1)
        if actor_net.shared_trunk:  # the target heads on the online trunk
            target_features = features
        else:
            target_features = target_critic.trunk(obs[0], obs[1])
        q = target_critic.values(target_features, obs[2], action)
    assert q.shape == (8, 2)
    not_done = (~nxt["terminated"]).float().reshape(-1)
    return nxt["reward"].reshape(-1) + 0.5 * not_done * q.min(dim=-1).values


@pytest.mark.parametrize("shared", [True, False])
def test_twin_critics_target_the_smaller_head_and_train_both(shared):
    """TD3's clipped double Q: y reads the smaller target head; each head regresses on
    it and the critic loss is the sum of the two."""
    loss, critic_net, actor_net = _td3_loss(shared)
    batch = _transitions()
    out = loss(batch)
    expected = _hand_target(loss, critic_net, actor_net, batch)
    torch.testing.assert_close(out["target_value"], expected, rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        features = critic_net.trunk(batch["gray_left"], batch["gray_right"])
        q = critic_net.values(features, batch["joints"], batch["action"])
    per_head = ((q - expected[:, None]) ** 2).mean(dim=0)
    torch.testing.assert_close(out["loss_value"], per_head.sum(), rtol=1e-5, atol=1e-6)
    out["loss_value"].backward()
    assert critic_net.head2[0].weight.grad.abs().sum() > 0


def test_target_policy_smoothing_adds_clipped_noise_to_pi_of_s_next():
    """y reads Q_T at pi(s') + eps, eps ~ N(0, sigma^2) clipped at 2.5 sigma, the
    action kept within its bound; sigma = 0 is the paper's target."""
    sigma = 0.04
    loss, critic_net, actor_net = _td3_loss(True, target_noise=sigma)
    batch = _transitions()
    torch.manual_seed(7)
    out = loss(batch)
    torch.manual_seed(7)
    noise = (torch.randn(8, 3) * sigma).clamp(-2.5 * sigma, 2.5 * sigma)
    expected = _hand_target(loss, critic_net, actor_net, batch, noise=noise)
    torch.testing.assert_close(out["target_value"], expected, rtol=1e-5, atol=1e-6)
    plain = _hand_target(loss, critic_net, actor_net, batch)
    assert not torch.allclose(out["target_value"], plain)
    with pytest.raises(ValueError, match="target_noise must be >= 0"):
        _td3_loss(True, target_noise=-0.1)


def test_colour_augmentation_permutes_channels_alike_across_cameras_and_steps():
    """Each transition gets one permutation of R, G, B, the same for both cameras
    and for s and s'; the images are otherwise untouched, the batch left as it was."""
    from fixrl.ddpg.augment import permute_colour_channels

    n, size = 64, 4
    base = torch.arange(3.0).reshape(1, 3, 1, 1).expand(n, 3, size, size)
    names = ("policy_color_left", "policy_color_right")
    batch = TensorDict(
        {
            names[0]: base.clone(),
            names[1]: base.clone() + 10,
            ("next", names[0]): base.clone() + 20,
            ("next", names[1]): base.clone() + 30,
            ("next", "reward"): torch.zeros(n, 1),
        },
        batch_size=[n],
    )
    torch.manual_seed(0)
    out = permute_colour_channels(batch, names)
    order = out[names[0]][:, :, 0, 0].long()  # channel c holds source order[c]
    assert all(sorted(row.tolist()) == [0, 1, 2] for row in order)
    for key, offset in (
        (names[1], 10),
        (("next", names[0]), 20),
        (("next", names[1]), 30),
    ):
        torch.testing.assert_close(out[key][:, :, 0, 0] - offset, order.float())
    assert len({tuple(r) for r in order.tolist()}) == 6  # every permutation occurs
    torch.testing.assert_close(batch[names[0]], base)  # the input is not changed
    with pytest.raises(ValueError, match="--policy-input rgb"):
        gray = TensorDict(
            {"g": torch.zeros(2, 1, 4, 4), ("next", "g"): torch.zeros(2, 1, 4, 4)},
            batch_size=[2],
        )
        permute_colour_channels(gray, ("g",))

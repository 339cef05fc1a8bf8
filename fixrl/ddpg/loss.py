"""DDPG's losses (eqs. 3-4) with one pass of Q_phi's trunk over the sampled states.

torchrl's ``DDPGLoss`` calls whole networks: on the sampled states s it runs Q_phi's
convolutional trunk three times (Q(s, a) for the critic loss, pi(s) reading the
shared trunk, Q(s, pi(s)) for the actor loss) and on s' twice (pi(s'), Q_T(s', .)).
The three passes over s compute the same features with the same weights.
``TrunkSharingDDPGLoss`` is a ``DDPGLoss`` whose ``forward`` computes them once and
runs only the heads on them:

    y         = r + gamma (1 - terminated) Q_T(s', pi(s'))        eq. 3 (no gradient)
    F         = trunk_phi(I_l, I_r)                                one pass, with grad
    L_Q       = mean (head_phi(F, q, a) - y)^2                     eq. 3's L2 loss
    L_pi      = -mean head_phi(sg(F), q, pi(sg(F), q))              eq. 4

with sg the stopped gradient and head_phi read with detached weights in L_pi, as
``DDPGLoss`` reads ``value_network_params.detach()``. Parameters, target parameters,
value estimator, state_dict and output keys are ``DDPGLoss``'s own, so ``HardUpdate``,
the optimizers and checkpoints see no difference; the losses and gradients equal
``DDPGLoss``'s up to float rounding (``tests/test_learner_parts.py``). With BatchNorm
(the paper's ``--batch-norm all``) the training-mode outputs are the same, but the
running statistics see s once per update instead of three times. A trunk of pi's own
(``--shared-trunk false``) still runs once on s for pi. Its speed-up is measured by
``benchmarks/bench_train.py`` (``docs/results/bench_train.json``, docs/learner.md).
No priority (``td_error``) is written back to the batch: T_buf samples uniformly.

Beyond the paper, two of TD3's changes (Fujimoto et al. 2018) as options, off by
default: target-policy smoothing (``target_noise``: y reads Q_T at pi(s') + eps, eps
Gaussian clipped at 2.5 std) and clipped double Q (a critic with ``twin=True``: both
heads regress on y = r + gamma (1 - terminated) min_h Q_T,h(s', .), pi's loss reads the
first head). The third, the delayed actor, is the agent's (``Agent.update``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch.func import functional_call
from torchrl.objectives import DDPGLoss
from torchrl.objectives.utils import distance_loss


class TrunkSharingDDPGLoss(DDPGLoss):
    """``DDPGLoss`` for ``FixationActor`` / ``FixationCritic``: one trunk pass on s.

    Same constructor as ``DDPGLoss``; the value network must be a module with
    ``trunk``, ``value(features, joints, action)`` and ``head_input``, the actor one
    with ``trunk``, ``shared_trunk`` and ``act(features, joints)``
    (``fixrl.models.actor_critic``), both reading (left, right, joints).
    """

    def __init__(self, actor_network, value_network, *, target_noise=0.0, **kwargs):
        for name, module, needs in (
            ("actor", actor_network.module, ("trunk", "act", "shared_trunk")),
            ("value", value_network.module, ("trunk", "value", "head_input")),
        ):
            missing = [a for a in needs if not hasattr(module, a)]
            if missing:
                raise TypeError(
                    f"TrunkSharingDDPGLoss needs a {name} network with {needs}; "
                    f"{type(module).__name__} lacks {missing}: use "
                    "fixrl.models.FixationActor/FixationCritic, or torchrl's DDPGLoss"
                )
        if not target_noise >= 0:
            raise ValueError(
                f"target_noise must be >= 0 (rad; 0: the paper's target), got "
                f"{target_noise}"
            )
        super().__init__(actor_network, value_network, **kwargs)
        # beyond the paper, TD3's target-policy smoothing: the std (rad) of the
        # Gaussian noise on pi(s') in the target, clipped at 2.5 std as TD3's 0.5 / 0.2
        self.target_noise = float(target_noise)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        actor, critic = self.actor_network.module, self.value_network.module
        obs_keys = self.actor_in_keys  # (left, right, joints)
        action_key = self.actor_network.out_keys[0]
        nxt = tensordict.get("next")

        # eq. 3's target Q_T(s', pi(s')), evaluated as DDPGLoss evaluates it
        with torch.no_grad():
            next_obs = [nxt.get(k) for k in obs_keys]
            if actor.shared_trunk:
                next_value = self._shared_trunk_target(next_obs)
            else:  # pi's own trunk online, Q_T whole
                left, right, joints = next_obs
                joints = joints.reshape(-1, joints.shape[-1])
                next_action = self._smoothed(actor(*next_obs).reshape(joints.shape))
                with self.target_value_network_params.to_module(
                    self.value_network, preserve_module_state=False
                ):
                    features = critic.trunk(left, right).reshape(joints.shape[0], -1)
                    next_value = critic.values(features, joints, next_action)
            # one head: Q_T; TD3's twin heads: the smaller of the two
            next_value = next_value.min(dim=-1).values
            not_terminated = (~nxt.get(self.tensor_keys.terminated)).float()
            gamma = self.value_estimator.gamma
            steps = tensordict.get("steps_to_next_obs", None)  # n-step transitions
            if steps is not None:
                gamma = gamma ** steps.reshape(not_terminated.shape)
            reward = nxt.get(self.tensor_keys.reward).reshape(-1)
            target = reward + (gamma * not_terminated).reshape(-1) * next_value

        # critic loss on the one trunk pass over s
        left, right, joints = (tensordict.get(k) for k in obs_keys)
        joints = joints.reshape(-1, joints.shape[-1])
        action = tensordict.get(action_key).reshape(-1, joints.shape[-1])
        features = critic.trunk(left, right).reshape(joints.shape[0], -1)
        pred_values = critic.values(features, joints, action)  # (B, heads)
        pred_value = pred_values[:, 0]
        # every head regresses on the one target (TD3: the sum of both losses)
        loss_value = sum(
            distance_loss(pred_values[:, h], target, self.loss_function).mean()
            for h in range(pred_values.shape[-1])
        )

        # eq. 4: pi on the same features (gradient stopped), Q's head frozen
        frozen = features.detach()
        pi_features = (
            frozen
            if actor.shared_trunk
            else actor.trunk(left, right).reshape(joints.shape[0], -1)
        )
        pi_action = actor.act(pi_features, joints)
        head = critic.head
        detached = {n: p.detach() for n, p in head.named_parameters()}
        q_pi = functional_call(
            head, detached, (critic.head_input(frozen, joints, pi_action),)
        )
        loss_actor = -q_pi.mean()

        with torch.no_grad():
            td_error = (pred_value - target).pow(2)
            return TensorDict(
                {
                    "loss_actor": loss_actor,
                    "loss_value": loss_value,
                    "td_error": td_error,
                    "pred_value": pred_value.detach(),
                    "target_value": target,
                    "pred_value_max": pred_value.max(),
                    "target_value_max": target.max(),
                },
                batch_size=[],
            )

    def _shared_trunk_target(self, next_obs: list[torch.Tensor]) -> torch.Tensor:
        """Q_T(s', pi(s')) when pi reads Q's trunk: DDPGLoss puts the target
        parameters of the pair (pi, Q) on the one trunk module, pi's online ones last,
        so Q_T's head reads the *online* trunk's features of s' (and pi reads them
        too). One online trunk pass serves both."""
        actor, critic = self.actor_network.module, self.value_network.module
        left, right, joints = next_obs
        joints = joints.reshape(-1, joints.shape[-1])
        features = critic.trunk(left, right).reshape(joints.shape[0], -1)
        action = self._smoothed(actor.act(features, joints))
        target = self.target_value_network_params.get("module")
        with target.get("head").to_module(critic.head, preserve_module_state=False):
            if critic.head2 is None:
                return critic.values(features, joints, action)
            with target.get("head2").to_module(
                critic.head2, preserve_module_state=False
            ):
                return critic.values(features, joints, action)

    def _smoothed(self, action: torch.Tensor) -> torch.Tensor:
        """pi(s') with TD3's clipped Gaussian noise, kept within the action bound
        (unchanged at target_noise = 0, the paper's target)."""
        if self.target_noise == 0:
            return action
        clip = 2.5 * self.target_noise
        noise = (torch.randn_like(action) * self.target_noise).clamp(-clip, clip)
        bound = self.actor_network.module.bound
        return (action + noise).clamp(-bound, bound)

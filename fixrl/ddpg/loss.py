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

    def __init__(self, actor_network, value_network, **kwargs):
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
        super().__init__(actor_network, value_network, **kwargs)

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
                next_action = actor(*next_obs)
                with self.target_value_network_params.to_module(
                    self.value_network, preserve_module_state=False
                ):
                    next_value = critic(*next_obs, next_action)
            not_terminated = (~nxt.get(self.tensor_keys.terminated)).float()
            gamma = self.value_estimator.gamma
            steps = tensordict.get("steps_to_next_obs", None)  # n-step transitions
            if steps is not None:
                gamma = gamma ** steps.reshape(not_terminated.shape)
            target = nxt.get(self.tensor_keys.reward) + gamma * not_terminated * (
                next_value
            )
            target = target.reshape(-1)

        # critic loss on the one trunk pass over s
        left, right, joints = (tensordict.get(k) for k in obs_keys)
        joints = joints.reshape(-1, joints.shape[-1])
        action = tensordict.get(action_key).reshape(-1, joints.shape[-1])
        features = critic.trunk(left, right).reshape(joints.shape[0], -1)
        pred_value = critic.value(features, joints, action).reshape(-1)
        loss_value = distance_loss(pred_value, target, self.loss_function).mean()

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
        action = actor.act(features, joints)
        target_head = self.target_value_network_params.get(("module", "head"))
        with target_head.to_module(critic.head, preserve_module_state=False):
            return critic.value(features, joints, action)

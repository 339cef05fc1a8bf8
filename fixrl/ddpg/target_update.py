"""Hard target-network update every K iterations, BatchNorm statistics included.

TorchRL's ``HardUpdate`` copies when its counter reaches the interval, i.e. every
interval + 1 ``step()`` calls, and copies only parameters that require grad, so the
running statistics of BatchNorm layers stay at their initial values in the target.
``HardUpdateEvery`` copies every ``every`` calls exactly, buffers included.
"""

from __future__ import annotations

from torchrl.objectives import DDPGLoss, HardUpdate


class HardUpdateEvery(HardUpdate):
    """Copy Q_phi into the target Q_T every ``every`` steps (eq. 3's "every K")."""

    def __init__(self, loss_module: DDPGLoss, *, every: int):
        if every < 1:
            raise ValueError(f"the target update period K must be >= 1, got {every}")
        super().__init__(loss_module, value_network_update_interval=every - 1)
        self.every = every
        self.n_copies = 0

    def step(self) -> None:
        copies_now = self.counter == self.value_network_update_interval
        super().step()
        if copies_now:
            self._copy_buffers()
            self.n_copies += 1

    def _copy_buffers(self) -> None:
        source = self.loss_module.value_network_params
        target = self.loss_module.target_value_network_params
        for key, value in source.items(include_nested=True, leaves_only=True):
            if not value.requires_grad:
                target.get(key).data.copy_(value.data)

    def state_dict(self):
        return {**super().state_dict(), "n_copies": self.n_copies}

    def load_state_dict(self, state_dict) -> None:
        super().load_state_dict(state_dict)
        self.n_copies = state_dict.get("n_copies", 0)

"""Everything a training run saves at a checkpoint and restores on ``--resume``.

``RunState`` gathers the learner's state in one object: the agent (networks, target,
optimizers, update count), the replay buffer, the GP filter, the global RNG streams,
the step and, for a synchronous collector, the env's episode generator. ``restore``
loads the latest usable checkpoint (or the previous one, with a warning, when the
latest is corrupt); ``save`` writes, verifies and installs a new one
(``fixrl.training.checkpoint``: a kill at any moment leaves one complete checkpoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fixrl.ddpg.agent import Agent
from fixrl.ddpg.replay import FilteredReplayBuffer, check_quantized_storage
from fixrl.training.checkpoint import (
    resume_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from fixrl.training.policy_file import policy_settings
from fixrl.transforms.gp_filter import GPOutlierFilter


@dataclass
class RunState:
    """The learner's state at a step; ``folder`` is the run's checkpoint folder."""

    folder: Path
    fingerprint: str
    agent: Agent
    buffer: FilteredReplayBuffer
    gp_filter: GPOutlierFilter | None
    step: int = 0
    env_rng: dict | None = None
    """The sync env's episode generator at ``step`` (None: async or a fresh run)."""
    adaptation: dict | None = None
    """The adaptive background model's state at ``step`` (``--adapt-background``)."""
    env_scene: dict | None = None
    """The sync env's scene state at ``step`` (None: async, a fresh run, or a
    checkpoint written before scenes could change)."""
    detector: dict | None = None
    """The sync env's detector at ``step``, for a run whose detector changes (None:
    otherwise, or a checkpoint written before it was saved)."""
    _rng: dict | None = None

    def restore(self) -> bool:
        """Load the latest usable checkpoint into every part; False if there is none.
        The global RNG streams are restored by ``restore_rng``, once the collector
        (whose construction draws exploration noise) is built."""
        state = resume_checkpoint(self.folder, self.buffer, self.fingerprint)
        if state is None:
            return False
        check_quantized_storage(self.buffer, self.folder)
        self.agent.load_state_dict(state["agent"])
        if self.gp_filter is not None:
            self.gp_filter.load_state_dict(state["filter"])
        self.step, self.env_rng = state["step"], state["env_rng"]
        self.env_scene = state.get("env_scene")
        self.adaptation = state.get("adaptation")
        self.detector = state.get("detector")
        self._rng = state["rng"]
        return True

    def restore_rng(self) -> None:
        """Python, NumPy and torch streams as they were at the checkpoint."""
        if self._rng is not None:
            set_rng_state(self._rng)

    def save(
        self,
        env_rng: dict | None = None,
        env_scene: dict | None = None,
        adaptation: dict | None = None,
        detector: dict | None = None,
    ) -> None:
        """Write a checkpoint of this step (``env_rng``, ``env_scene``: a sync env's
        episode generator and scene state at its current episode's reset;
        ``adaptation``: the adaptive background model's state; ``detector``: the
        env's detector, for a run whose detector changes, which its evaluations
        read: ``detector_of``)."""
        state = {
            "agent": self.agent.state_dict(),
            "rng": rng_state(),
            "step": self.step,
            "env_rng": env_rng,
            "env_scene": env_scene,
            "adaptation": adaptation,
            "detector": detector,
            "filter": self.gp_filter.state_dict() if self.gp_filter else None,
        }
        save_checkpoint(
            self.folder,
            state,
            self.buffer,
            self.fingerprint,
            self.step,
            buffer_size=len(self.buffer),
            dropped=int(self.buffer.n_dropped),
            policy=policy_settings(self.agent.cfg),
        )

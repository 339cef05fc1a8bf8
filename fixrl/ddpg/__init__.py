"""DDPG (SII-B) from TorchRL components: the agent, its loss, the hard target
update, the filtered replay buffer, n-step returns and the colour augmentation."""

"""Networks: the tied autoencoder (Fig. 5) and the actor-critic (Fig. 3)."""

from fixrl.models.autoencoder import AutoencoderConfig, TiedAutoencoder
from fixrl.models.stacked import StackedAutoencoders

__all__ = ["AutoencoderConfig", "StackedAutoencoders", "TiedAutoencoder"]

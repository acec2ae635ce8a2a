"""sb3_hpg: Deep Homomorphic Policy Gradient (DHPG) algorithms for Stable-Baselines3."""

from sb3_hpg.td3 import HomomorphicTD3

__version__ = "0.1.0"

__all__ = ["HomomorphicTD3", "__version__"]

from sb3_hpg.sac_ae.algo import SACAE
from sb3_hpg.sac_ae.policies import CnnPolicy, PixelDecoder

__all__ = ["SACAE", "CnnPolicy", "PixelDecoder"]

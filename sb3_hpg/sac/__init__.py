from sb3_hpg.sac.algo import HomomorphicSAC
from sb3_hpg.sac.policies import CnnPolicy, MlpPolicy

__all__ = ["CnnPolicy", "HomomorphicSAC", "MlpPolicy"]

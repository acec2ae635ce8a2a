from sb3_hpg.td3.algo import HomomorphicTD3
from sb3_hpg.td3.policies import CnnPolicy, MlpPolicy

__all__ = ["CnnPolicy", "HomomorphicTD3", "MlpPolicy"]

from sb3_hpg.deepmdp.algo import DeepMDP
from sb3_hpg.deepmdp.policies import CnnPolicy, MlpPolicy

__all__ = ["CnnPolicy", "DeepMDP", "MlpPolicy"]

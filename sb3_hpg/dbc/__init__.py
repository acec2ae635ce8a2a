from sb3_hpg.dbc.algo import DBC
from sb3_hpg.dbc.policies import CnnPolicy, MlpPolicy

__all__ = ["DBC", "CnnPolicy", "MlpPolicy"]

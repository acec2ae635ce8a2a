"""
The two SAC-family weighting choices of the authors' table, each measured once (decided in RESULTS, "The authors' agents,
update for update"): (a) the TD loss against the auxiliary losses on the shared encoder -- the norm ratio and cosine of
the gradients of sum_j mse and of the homomorphism + abstract-critic losses on the encoder's weights (HomomorphicSAC,
paper table, pixels, after 600 env steps, 5 batches); (b) the lifting loss's gradient on the acting policy against the
SAC actor loss's, with the sum and the mean over the abstract action dimensions (|A| = 6, states table, weight 1).

    OMP_NUM_THREADS=1 python benchmarks/bench_sac_family_weighting.py   # -> results/sac_family_weighting.json
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import gymnasium as gym
import numpy as np
import torch as th
from toy_envs import PointImageEnv

from sb3_hpg import HomomorphicSAC
from sb3_hpg.common.homomorphism import gradient_norm_ratio

th.set_num_threads(1)
out = {}
# (a) TD vs auxiliary losses on the encoder, paper table on pixels, after 600 env steps
m = HomomorphicSAC(
    "CnnPolicy",
    PointImageEnv(size=32, max_steps=50),
    defaults="paper",
    learning_starts=200,
    buffer_size=2000,
    lifting_samples=8,
    seed=0,
    policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=50)),
)
m.learn(600)
enc = list(m.policy.critic.features_extractor.parameters())
ratios = []
for i in range(5):
    th.manual_seed(i)
    batch = m._encode_batch(m._sample_batch(256))
    td_loss, q, target = m._critic_loss(batch)  # 0.5 * sum_j mse
    losses = m._abstract_critic_losses(batch, target, q)
    aux = losses.homomorphism + losses.abstract_critic
    r, cos = gradient_norm_ratio(td_loss / m.critic_loss_scale, aux, enc)  # ||grad sum_j mse|| / ||grad aux||
    ratios.append((r, cos))
out["td_over_aux_encoder_grad_norm(sum_j mse, paper pixels, 600 steps)"] = [round(r, 3) for r, _ in ratios]
out["cosine"] = [round(c, 3) for _, c in ratios]


# (b) lifting (sum vs mean) against the SAC actor loss on the acting policy, |A| = 6 (a 6-d action space)
class Box6(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (17,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.s = self.np_random.uniform(-1, 1, 17).astype(np.float32)
        return self.s, {}

    def step(self, a):
        self.t += 1
        self.s = np.clip(self.s + 0.1 * np.concatenate([a, a, a[:5]]), -1, 1).astype(np.float32)
        return self.s, float(-np.square(self.s).mean()), False, self.t >= 100, {}


for reduction in ("sum", "mean"):
    m = HomomorphicSAC(
        "MlpPolicy",
        Box6(),
        defaults="states",
        lifting_reduction=reduction,
        learning_starts=200,
        buffer_size=2000,
        seed=0,
    )
    m.learn(700)
    rs = []
    for i in range(5):
        th.manual_seed(i)
        batch = m._encode_batch(m._sample_batch(256))
        losses = m._actor_losses(batch)
        r, _ = gradient_norm_ratio(
            m.lifting_coef * losses["lifting_loss"], losses["actor_loss"], m.policy.actor_parameters()
        )
        rs.append(round(r, 3))
    out[f"lifting_over_sac_actor_grad_norm(|A|=6, states table, coef 1, {reduction})"] = rs
print(json.dumps(out, indent=1))
(Path(__file__).resolve().parent / "results" / "sac_family_weighting.json").write_text(json.dumps(out, indent=1))

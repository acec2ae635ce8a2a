"""DeepMDP (Gelada et al., ICML 2019) on this package's SAC batch path."""

from typing import ClassVar

from stable_baselines3.common.policies import BasePolicy

from sb3_hpg.common.representation import LatentModelSAC
from sb3_hpg.deepmdp.policies import CnnPolicy, DeepMDPPolicy, MlpPolicy


class DeepMDP(LatentModelSAC):
    """
    DeepMDP (Gelada et al., ICML 2019): SAC whose encoder phi is trained, with the critic, by the DeepMDP latent
    losses, one of the DHPG paper's pixel baselines (run there from the DBC code base's DeepMDP agent).

    Losses of each gradient step, on the 1-step fields of the batch (z = phi(o_t) with gradient, z' the target
    encoder's phi(o_{t+1}), a fixed target), back-propagated together with the critic's soft n-step TD loss:

    - transition loss (weight ``transition_coef``): with the policy's ``transition_model="gaussian"`` (default) the
      NLL of z' under P_hat(. | z, a); with ``"deterministic"`` ``||P_hat(z, a) - z'||^2``; terminal steps masked.
      It trains P_hat and the encoder.
    - reward loss (weight ``reward_coef``): ``(R_hat(z, a) - r_t)^2``; it trains R_hat and the encoder.

    The actor reads phi's features detached. Not implemented: the DeepMDP paper's Lipschitz (gradient penalty)
    regularisation of P_hat and R_hat, and the DBC code base's optional pixel decoder (see README, "Baselines: DBC,
    DeepMDP, SAC-AE").

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param transition_coef: weight of the transition loss (default 1)
    :param reward_coef: weight of the reward loss (default 1)
    :param kwargs: the arguments of :class:`~sb3_hpg.common.representation.RepresentationSAC` (``learning_rate``,
        ``n_steps``, ``augment_images``, ``policy_delay``, ``ent_coef``, ...) and of SB3's ``SAC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    policy: DeepMDPPolicy

"""Policies of DeepMDP: SAC with a latent transition model and a latent reward model."""

from sb3_hpg.common.representation import LatentModelSACPolicy
from sb3_hpg.common.torch_layers import DrQv2Encoder


class DeepMDPPolicy(LatentModelSACPolicy):
    """
    Policy of DeepMDP: SB3's SAC actor and twin critic on a shared encoder E (trained by the critic and the
    DeepMDP latent losses; the actor reads it detached), and ``representation``, a
    :class:`~sb3_hpg.common.latent_models.LatentModel` on E's features: the latent transition model P_hat(z' | z, a)
    and the latent reward model R_hat(z, a) (DeepMDP's, and the DBC code base's DeepMDP agent's).

    Parameters: those of :class:`~sb3_hpg.common.representation.LatentModelSACPolicy` (``transition_model``:
    ``"gaussian"``, default, the probabilistic model of the DBC code base's DeepMDP agent, which the DHPG paper
    ran; ``"deterministic"``, the DeepMDP paper's point prediction) and
    :class:`~sb3_hpg.common.representation.RepresentationSACPolicy`.
    """

    algorithm_name = "DeepMDP"
    reward_input = "latent_action"


MlpPolicy = DeepMDPPolicy


class CnnPolicy(DeepMDPPolicy):
    """DeepMDP policy for pixel observations: :class:`DeepMDPPolicy` with ``DrQv2Encoder`` (50 features) by default."""

    default_features_extractor_class = DrQv2Encoder

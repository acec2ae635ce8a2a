"""Bad constructor arguments get one clear error naming the argument, the algorithm and what was meant."""

from __future__ import annotations

import gymnasium as gym
import pytest

from sb3_hpg import DrQ, DrQV2, HomomorphicSAC, HomomorphicTD3
from sb3_hpg.common.noise import LinearNormalActionNoise


@pytest.mark.parametrize(
    ("algo", "kwargs", "match"),
    [
        (
            HomomorphicTD3,
            {"lifting_coef": 1.0},
            r"HomomorphicTD3\(\) got an unexpected keyword argument 'lifting_coef'.*argument of .*HomomorphicSAC",
        ),
        (HomomorphicSAC, {"lifting_coeff": 1.0}, r"HomomorphicSAC\(\) .* 'lifting_coeff'; did you mean 'lifting_coef'"),
        (HomomorphicSAC, {"lax_los_coef": 1.0}, r"did you mean 'lax_loss_coef'"),
        (HomomorphicTD3, {"polcy_delay": 2}, r"HomomorphicTD3\(\) .*did you mean 'policy_delay'"),
        (
            HomomorphicTD3,
            {"policy_kwargs": {"net_archs": [8]}},
            r"policy_kwargs of HomomorphicTD3: .* 'net_archs'; did you mean 'net_arch'",
        ),
        (
            HomomorphicSAC,
            {"policy_kwargs": {"abstract_state_dims": 4}},
            r"policy_kwargs of HomomorphicSAC: .*did you mean 'abstract_state_dim'",
        ),
    ],
)
def test_unknown_keywords_name_the_algorithm_and_the_closest_argument(algo, kwargs, match: str) -> None:
    with pytest.raises(TypeError, match=match):
        algo("MlpPolicy", gym.make("Pendulum-v1"), **kwargs)


@pytest.mark.parametrize("algo", [HomomorphicTD3, HomomorphicSAC, DrQV2, DrQ])
@pytest.mark.parametrize("value", [-5, 1.5])
def test_learning_starts_must_be_a_nonnegative_integer(algo, value) -> None:
    with pytest.raises(ValueError, match=r"learning_starts must be an integer >= 0"):
        algo("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=value)


@pytest.mark.parametrize("name", ["exploration_noise_initial", "exploration_noise_final"])
def test_negative_exploration_sd_names_the_argument(name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name} \(an SD of the exploration noise\) must be >= 0, got -0.5"):
        HomomorphicTD3("MlpPolicy", gym.make("Pendulum-v1"), **{name: -0.5})
    with pytest.raises(ValueError, match=r"initial_sigma and final_sigma .* must be >= 0"):
        LinearNormalActionNoise(mean=[0.0], initial_sigma=1.0, final_sigma=-0.1)


def test_valid_arguments_still_build() -> None:
    model = HomomorphicSAC("MlpPolicy", gym.make("Pendulum-v1"), lifting_coef=2.0, learning_starts=0)
    assert model.lifting_coef == 2.0 and model.learning_starts == 0

"""
The SAC family's part of ``check_authors_reference.py``: ``--algo drq`` (``DrQ(defaults="authors")`` against
``agents/sac.py``'s ``SACAgent``) and ``--algo hpg_sac`` (``HomomorphicSAC(defaults="authors")`` against
``agents/stochastic_hpg.py``'s ``StochasticHPGAgent``), states and pixels (9x84x84), |A| = 1 and 6.

- ``drq``, states: ``SACAgent.update`` as released. Pixels: the authors' SAC agent reads states only
  (``utils._PIXEL_AGENTS`` has no ``sac``); the reference is then their own pixel path, as ``stochastic_hpg.py``
  runs it, around ``SACAgent``: ``PixelEncoder`` with its own Adam, o_t encoded with gradient and o_{t+n} by the
  same encoder without, ``update_critic`` on the features (the encoder stepped with it), ``update_actor_and_alpha``
  on the detached features, the critic's Polyak update.
- ``hpg_sac``: ``StochasticHPGAgent.update`` as released (``cfgs/agent/stochastichpg.yaml``: ``use_aug: false``),
  and on pixels also with ``use_aug: true`` (``stochastichpg_aug.yaml``; ours ``augment_images=True``), their
  ``RandomShiftsAug`` rounded to integers (``authors_reference_common.RoundedShift``: its bilinear ``grid_sample`` is
  our integer shift only up to fp32 rounding; checked equal to ours after rounding, from the same draws, and recorded
  as the case's ``checks["augmentation"]``). ``drq`` has no augmented case: the authors' SAC agent does not augment
  (their table, ours: ``augment_images=False``).

Both sides take the same draws: ``torch.manual_seed`` before each update and ``authors_reference_common.reference_draws``
(the lax bisimulation permutation); ours follows their order of draws under the ``"authors"`` table. CPU, fp32. Every
case, the augmented one included, is checked at ``authors_reference_common.TIGHT``.
"""

from __future__ import annotations

import argparse
import functools
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from authors_reference_common import (
    Case,
    Pair,
    RoundedShift,
    actor_pairs,
    check_rounded_shift,
    copy_to_reference,
    critic_pairs,
    import_authors,
    in_our_convolution_layout,
    linear_pairs,
    linears,
    module_pairs,
    pixel_batches,
    reference_batch,
    samples,
    state_batches,
    sync_optimisers,
)

PIXELS = (9, 84, 84)


class SpacesEnv(gym.Env):
    """Spaces only: the model is built on it, never trained on it."""

    def __init__(self, observation_space: gym.Space, action_dim: int) -> None:
        self.observation_space = observation_space
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


def spaces_env(pixels: bool, obs_dim: int, action_dim: int) -> SpacesEnv:
    space = (
        gym.spaces.Box(0, 255, PIXELS, np.uint8) if pixels else gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    )
    return SpacesEnv(space, action_dim)


def temperature_pair(model: Any, agent: Any) -> Pair:
    return Pair("log_alpha", [model.log_ent_coef], agent.log_alpha)


def our_update(model: Any, batch: dict[str, th.Tensor], k: int) -> dict[str, float]:
    assert model._n_updates == k - 1
    return model.train_on_samples(samples(batch))


def as_float(batch: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
    return {key: value.float() for key, value in batch.items()}


# ------------------------------------------------------------------------------------------------------- drq
def drq_case(
    args: argparse.Namespace,
    pixels: bool,
    action_dim: int,
    mixed_precision: str | None = None,
    reference_in_our_layout: bool = True,
) -> Case:
    from sb3_hpg import DrQ

    modules = import_authors(args.hpg_path, ["agents.sac", "models.cnn"])
    obs_dim = args.obs_dim
    th.manual_seed(0)
    model = DrQ(
        "CnnPolicy" if pixels else "MlpPolicy",
        spaces_env(pixels, obs_dim, action_dim),
        defaults="authors",
        buffer_size=16,
        replay_buffer_kwargs=dict(frame_stack=3) if pixels else None,
        mixed_precision=mixed_precision,
        seed=0,
        device="cpu",
    )
    state_dim = 50 if pixels else obs_dim
    agent = modules["agents.sac"].SACAgent(
        obs_shape=(state_dim,),
        action_shape=(action_dim,),
        device="cpu",
        lr=1e-4,
        beta=0.9,
        feature_dim=50,
        hidden_dim=256,
        linear_approx=False,
        init_temperature=0.01,
        alpha_lr=0.1,
        alpha_beta=0.5,
        actor_log_std_min=-10,
        actor_log_std_max=2,
        actor_update_freq=2,
        critic_target_tau=0.01,
        critic_target_update_freq=2,
        num_expl_steps=2000,
    )
    policy = model.policy
    pairs = [
        *actor_pairs("actor", policy.actor, agent.actor),
        *critic_pairs("critic", policy.critic.q_networks, agent.critic),
        *critic_pairs("critic_target", policy.critic_target.q_networks, agent.critic_target),
        temperature_pair(model, agent),
    ]
    ours_opts = [policy.critic.optimizer, policy.actor.optimizer, model.ent_coef_optimizer]
    theirs_opts = [agent.critic_opt, agent.actor_opt, agent.log_alpha_opt]
    encoder = None
    if pixels:
        encoder = modules["models.cnn"].PixelEncoder(PIXELS, 50)
        if reference_in_our_layout:  # the checks in one convolution layout (see in_our_convolution_layout)
            in_our_convolution_layout(model, encoder.convnet)
        encoder_opt = th.optim.Adam(encoder.parameters(), lr=1e-4)
        pairs = [*module_pairs("encoder", policy.critic.features_extractor, encoder), *pairs]
        theirs_opts.append(encoder_opt)
    copy_to_reference(pairs)

    def reference_update(batch: dict[str, th.Tensor], k: int) -> dict[str, float]:
        if not pixels:
            metrics = agent.update(reference_batch(batch), k)
            return {key: float(value) for key, value in metrics.items()}
        b = as_float(batch)
        encoder_opt.zero_grad(set_to_none=True)
        obs = encoder(b["obs"])
        with th.no_grad():
            next_obs = encoder(b["next_obs"])
        metrics = agent.update_critic(obs, b["action"], b["reward"], b["discount"], next_obs, k)
        encoder_opt.step()
        if k % agent.actor_update_freq == 0:
            metrics.update(agent.update_actor_and_alpha(obs.detach(), k))
        if k % agent.critic_target_update_freq == 0:
            modules["agents.sac"].utils.soft_update_params(agent.critic, agent.critic_target, agent.critic_target_tau)
        return {key: float(value) for key, value in metrics.items()}

    def sync() -> set[str]:
        copy_to_reference(pairs)
        return sync_optimisers(pairs, ours_opts, theirs_opts)

    batches = (
        functools.partial(pixel_batches, args.batch_seed, args.updates, args.pixel_batch_size, action_dim)
        if pixels
        else functools.partial(state_batches, args.batch_seed, args.updates, args.batch_size, obs_dim, action_dim)
    )
    return Case(
        name=f"drq_{'pixels' if pixels else 'states'}_a{action_dim}",
        pairs=pairs,
        sync=sync,
        ours_update=functools.partial(our_update, model),
        reference_update=reference_update,
        loss_names=dict(critic_loss="critic_loss", actor_loss="actor_loss", ent_coef_loss="alpha_loss"),
        batches=batches,
        settings=dict(
            algo="drq",
            pixels=pixels,
            action_dim=action_dim,
            batch_size=args.pixel_batch_size if pixels else args.batch_size,
            reference="agents/sac.py SACAgent"
            + (" on their PixelEncoder (stochastic_hpg.py's pixel path)" if pixels else ""),
        ),
    )


# --------------------------------------------------------------------------------------------------- hpg_sac
def hpg_sac_case(
    args: argparse.Namespace,
    pixels: bool,
    action_dim: int,
    use_aug: bool = False,
    mixed_precision: str | None = None,
    reference_in_our_layout: bool = True,
) -> Case:
    from sb3_hpg import HomomorphicSAC

    modules = import_authors(args.hpg_path, ["agents.stochastic_hpg"])
    obs_dim = args.obs_dim
    th.manual_seed(0)
    model = HomomorphicSAC(
        "CnnPolicy" if pixels else "MlpPolicy",
        spaces_env(pixels, obs_dim, action_dim),
        defaults="authors",
        augment_images=use_aug,
        buffer_size=16,
        replay_buffer_kwargs=dict(frame_stack=3) if pixels else None,
        mixed_precision=mixed_precision,
        diagnostics_interval=0,
        seed=0,
        device="cpu",
    )
    agent = modules["agents.stochastic_hpg"].StochasticHPGAgent(
        obs_shape=PIXELS if pixels else (obs_dim,),
        action_shape=(action_dim,),
        device="cpu",
        lr=1e-4,
        feature_dim=50,
        abstraction_type="base",
        hpg_update_type="double",
        transition_model_type="probabilistic",
        pixel_obs=pixels,
        hidden_dim=256,
        linear_approx=False,
        init_temperature=0.01,
        alpha_lr=0.1,
        actor_log_std_min=-10,
        actor_log_std_max=2,
        matching_dims=False,
        critic_target_tau=0.01,
        num_expl_steps=2000,
        update_every_steps=2,
        clipped_noise=True,
        use_aug=use_aug,
        homomorphic_coef=1,
        lifting_weight=100,
        lifting_repeat_obs=100,
        stddev_schedule="linear(1.0,0.1,100000)",
    )
    policy, h = model.policy, model.policy.homomorphism
    z_dim = policy.abstract_state_dim
    transition = linears(h.transition_model.net)
    tm = agent.transition_model
    pairs = [
        *actor_pairs("actor", policy.actor, agent.actor),
        *actor_pairs("actor_target", policy.actor_target, agent.actor_target),
        *critic_pairs("critic", policy.critic.q_networks, agent.critic),
        *critic_pairs("critic_target", policy.critic_target.q_networks, agent.critic_target),
        *actor_pairs("abstract_actor", policy.abstract_actor, agent.abstract_actor),
        *actor_pairs("abstract_actor_target", policy.abstract_actor_target, agent.abstract_actor_target),
        *critic_pairs("abstract_critic", policy.abstract_critic.q_networks, agent.abstract_critic),
        *critic_pairs("abstract_critic_target", policy.abstract_critic_target.q_networks, agent.abstract_critic_target),
        *linear_pairs("f", linears(h.state_encoder), linears(agent.state_encoder.encoder)),
        *linear_pairs("g", linears(h.action_encoder), linears(agent.action_encoder.encoder)),
        *linear_pairs("reward_model", linears(h.reward_model), linears(agent.reward_predictor.fc)),
        *linear_pairs("transition.fc", transition[:-1], linears(tm.fc)),
        Pair("transition.mu.weight", [transition[-1].weight], tm.fc_mu.weight, rows=(0, z_dim)),
        Pair("transition.mu.bias", [transition[-1].bias], tm.fc_mu.bias, rows=(0, z_dim)),
        Pair("transition.sigma.weight", [transition[-1].weight], tm.fc_sigma.weight, rows=(z_dim, 2 * z_dim)),
        Pair("transition.sigma.bias", [transition[-1].bias], tm.fc_sigma.bias, rows=(z_dim, 2 * z_dim)),
        temperature_pair(model, agent),
    ]
    ours_opts = [
        policy.critic.optimizer,
        policy.actor.optimizer,
        policy.abstract_actor.optimizer,
        h.optimizer,
        policy.abstract_critic.optimizer,
        model.ent_coef_optimizer,
    ]
    theirs_opts = [
        agent.critic_optimizer,
        agent.actor_optimizer,
        agent.abstract_actor_optimizer,
        agent.abstract_critic_optimizer,
        agent.log_alpha_opt,
        agent.action_encoder_optimizer,
        agent.state_encoder_optimizer,
        agent.reward_predictor_optimizer,
        agent.transition_model_optimizer,
    ]
    if pixels:
        pairs = [*module_pairs("encoder", policy.critic.features_extractor, agent.pixel_encoder), *pairs]
        theirs_opts.append(agent.pixel_encoder_optimizer)
        if reference_in_our_layout:  # the checks in one convolution layout (see in_our_convolution_layout)
            in_our_convolution_layout(model, agent.pixel_encoder.convnet)
    checks = {}
    if use_aug:  # identical images on both sides: their bilinear shift rounded to our integer shift (RoundedShift)
        checks["augmentation"] = check_rounded_shift(agent.aug)
        agent.aug = RoundedShift(agent.aug)
    copy_to_reference(pairs)

    def reference_update(batch: dict[str, th.Tensor], k: int) -> dict[str, float]:
        metrics = agent.update(reference_batch(batch), k)
        return {key: float(value) for key, value in metrics.items()}

    def sync() -> set[str]:
        copy_to_reference(pairs)
        return sync_optimisers(pairs, ours_opts, theirs_opts)

    batches = (
        functools.partial(pixel_batches, args.batch_seed, args.updates, args.pixel_batch_size, action_dim)
        if pixels
        else functools.partial(state_batches, args.batch_seed, args.updates, args.batch_size, obs_dim, action_dim)
    )
    return Case(
        name=f"hpg_sac_{'pixels' if pixels else 'states'}{'_aug' if use_aug else ''}_a{action_dim}",
        pairs=pairs,
        sync=sync,
        ours_update=functools.partial(our_update, model),
        reference_update=reference_update,
        loss_names=dict(
            critic_loss="critic_loss",
            actor_loss="actor_loss",
            ent_coef_loss="alpha_loss",
            abstract_critic_loss="abs_critic_loss",
            transition_loss="transition_loss",
            reward_loss="reward_loss",
            lax_bisimulation_loss="homomorphic_loss",
            abstract_actor_loss="abs_actor_loss",
            lifting_loss="lifting_loss_abs_to_act",
        ),
        batches=batches,
        settings=dict(
            algo="hpg_sac",
            pixels=pixels,
            use_aug=use_aug,
            action_dim=action_dim,
            batch_size=args.pixel_batch_size if pixels else args.batch_size,
            reference="agents/stochastic_hpg.py StochasticHPGAgent (hpg_update_type double)"
            + (", its RandomShiftsAug rounded to integers (RoundedShift)" if use_aug else ""),
        ),
        checks=checks,
    )


def drq_cases(args: argparse.Namespace) -> list[Case]:
    return [drq_case(args, pixels, a) for pixels in args.observations for a in args.action_dims]


def hpg_sac_cases(args: argparse.Namespace) -> list[Case]:
    cases = [hpg_sac_case(args, pixels, a) for pixels in args.observations for a in args.action_dims]
    if True in args.observations:
        cases.append(hpg_sac_case(args, True, max(args.action_dims), use_aug=True))
    return cases


#: --algo name -> the cases it checks (check_authors_reference.py reads this)
ALGOS = {"drq": drq_cases, "hpg_sac": hpg_sac_cases}
#: --algo name -> (our model, the reference's update) builders for the speed measurement: a case with a dtype, the
#: reference as published (its convolutions in NCHW)
SPEED = {
    "drq": lambda args, pixels, a, mp: drq_case(args, pixels, a, mixed_precision=mp, reference_in_our_layout=False),
    "hpg_sac": lambda args, pixels, a, mp: hpg_sac_case(
        args, pixels, a, mixed_precision=mp, reference_in_our_layout=False
    ),
}

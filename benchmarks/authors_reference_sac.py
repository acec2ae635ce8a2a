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

Their step numbering: update k is their ``update(replay_iter, step)`` at step ``2000 + k - 1``
(``authors_reference_common.AUTHORS_FIRST_STEP``: their training's first update), so their actor, temperature and
targets step at the first update (``step % 2 == 0``), as ours under the ``"authors"`` tables
(``delayed_updates_at_first_step=True``). Each state case notes (``notes["phase"]``) what ours without that option
differs from their first update (the temperature's step: log alpha 0.1 apart at ``alpha_lr`` 0.1).

Also (``authors_reference_common``'s docstring): their initialisation against ours (``checks["initialisation"]``:
every Linear layer orthogonal with zero biases on both sides, each actor's mean and log-SD rows mutually orthogonal,
their one ``Linear(256, 2|A|)``, ours ``joint_orthogonal_head=True``; the cross block of separate heads is noted);
terminal cases (``*_terminal``, states: 25% of the rows terminal, theirs fed discount 0 there; the parameters and
losses that the homomorphism losses' handling of terminal rows moves by design are reported, not gated:
:data:`HPG_SAC_TERMINAL_BY_DESIGN`); free running (states, ``--free-updates`` updates without re-sync against the
reference's own rounding drift, :func:`free_running_checks`).
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from authors_reference_common import (
    AUTHORS_FIRST_STEP,
    FREE,
    Case,
    Pair,
    RoundedShift,
    actor_pairs,
    check_rounded_shift,
    copy_to_reference,
    critic_pairs,
    difference_statistics,
    free_running,
    head_cross_block,
    import_authors,
    in_our_convolution_layout,
    initialisation_check,
    linear_pairs,
    linears,
    module_pairs,
    pixel_batches,
    reference_batch,
    reference_draws,
    samples,
    state_batches,
    sync_optimisers,
    with_terminal_rows,
)

PIXELS = (9, 84, 84)
#: the terminal cases of ``hpg_sac``: what ours and theirs (fed discount 0 at the terminal rows) treat differently by
#: design, reported and not gated (authors_reference_common's docstring). The lax bisimulation target's W2 weight is
#: ours gamma^n and theirs the 0 discount at a terminal row, our transition NLL leaves terminal rows out where theirs
#: averages over every row: f, g and the transition model differ, and with them (the stepped f and g) the abstract
#: critic and actor, their targets, and the losses read from them. The critic, its target, the actor, its target,
#: the temperature and the reward model (whose loss reads the transition model before the step) stay gated.
HPG_SAC_TERMINAL_BY_DESIGN = {
    **dict.fromkeys(("f", "g", "transition"), "the lax W2 weight (ours gamma^n, theirs 0) and the masked NLL"),
    **dict.fromkeys(
        ("abstract_critic", "abstract_critic_target", "abstract_actor", "abstract_actor_target"),
        "read the stepped f and g",
    ),
    **dict.fromkeys(
        ("lax_bisimulation_loss", "transition_loss", "abstract_critic_loss", "abstract_actor_loss", "lifting_loss"),
        "losses of the parameters above",
    ),
}


def reference_step(k: int) -> int:
    """Their step at our update k: their training's numbering (``AUTHORS_FIRST_STEP``, even: actor and targets)."""
    return AUTHORS_FIRST_STEP + k - 1


def case_batches(args: argparse.Namespace, pixels: bool, action_dim: int, updates: int, terminal: bool) -> Callable:
    """The case's batches: the same for every case of a setting; ``terminal``: 25% of the rows terminal."""
    if pixels:
        make = functools.partial(pixel_batches, args.batch_seed, updates, args.pixel_batch_size, action_dim)
    else:
        make = functools.partial(state_batches, args.batch_seed, updates, args.batch_size, args.obs_dim, action_dim)
    if not terminal:
        return make
    return lambda: with_terminal_rows(make(), seed=args.batch_seed + 1)


def actor_layers(actor: Any) -> list[Any]:
    """An SB3 SAC actor's Linear layers as their ``StochasticActor.policy``'s (the heads: one of theirs)."""
    return [*linears(actor.latent_pi), [actor.mu, actor.log_std]]


def actor_head_cross(actor: Any) -> float:
    return head_cross_block(th.cat([actor.mu.weight, actor.log_std.weight]), actor.mu.out_features)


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
def make_drq(pixels: bool, obs_dim: int, action_dim: int, mixed_precision: str | None = None, **kwargs: Any) -> Any:
    from sb3_hpg import DrQ

    return DrQ(
        "CnnPolicy" if pixels else "MlpPolicy",
        spaces_env(pixels, obs_dim, action_dim),
        defaults="authors",
        buffer_size=16,
        replay_buffer_kwargs=dict(frame_stack=3) if pixels else None,
        mixed_precision=mixed_precision,
        seed=0,
        device="cpu",
        **kwargs,
    )


def drq_case(
    args: argparse.Namespace,
    pixels: bool,
    action_dim: int,
    mixed_precision: str | None = None,
    reference_in_our_layout: bool = True,
    terminal: bool = False,
    updates: int | None = None,
    model_kwargs: dict[str, Any] | None = None,
    init_check: bool = False,
) -> Case:
    """
    One ``drq`` case (see the module docstring). ``terminal``: 25% of the rows terminal; ``updates``: the number of
    batches (default ``--updates``); ``model_kwargs``: given to ours (the phase note); ``init_check``: compare the two
    sides' initialisations (``checks["initialisation"]``).
    """
    modules = import_authors(args.hpg_path, ["agents.sac", "models.cnn"])
    obs_dim = args.obs_dim
    th.manual_seed(0)
    model = make_drq(pixels, obs_dim, action_dim, mixed_precision, **(model_kwargs or {}))
    state_dim = 50 if pixels else obs_dim
    th.manual_seed(0)  # their initialisation drawn from the seed ours was (checks["initialisation"])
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
    checks = {}
    if init_check:
        separate = make_drq(pixels, obs_dim, action_dim, policy_kwargs=dict(joint_orthogonal_head=False))
        checks["initialisation"] = initialisation_check(
            ours=dict(
                actor=actor_layers(policy.actor),
                q1=linears(policy.critic.q_networks[0]),
                q2=linears(policy.critic.q_networks[1]),
            ),
            theirs=dict(
                actor=linears(agent.actor.policy), q1=linears(agent.critic.Q1_net), q2=linears(agent.critic.Q2_net)
            ),
            heads=dict(actor=action_dim),
            separate_heads=dict(actor=actor_head_cross(separate.policy.actor)),
        )
    copy_to_reference(pairs)

    def reference_update(batch: dict[str, th.Tensor], k: int, stored: bool = False) -> dict[str, float]:
        step = reference_step(k)
        if not pixels:
            metrics = agent.update(reference_batch(batch, stored), step)
            return {key: float(value) for key, value in metrics.items()}
        b = as_float(batch)
        discount = next(reference_batch(b, stored))[3]
        encoder_opt.zero_grad(set_to_none=True)
        obs = encoder(b["obs"])
        with th.no_grad():
            next_obs = encoder(b["next_obs"])
        metrics = agent.update_critic(obs, b["action"], b["reward"], discount, next_obs, step)
        encoder_opt.step()
        if step % agent.actor_update_freq == 0:
            metrics.update(agent.update_actor_and_alpha(obs.detach(), step))
        if step % agent.critic_target_update_freq == 0:
            modules["agents.sac"].utils.soft_update_params(agent.critic, agent.critic_target, agent.critic_target_tau)
        return {key: float(value) for key, value in metrics.items()}

    def sync() -> set[str]:
        copy_to_reference(pairs)
        return sync_optimisers(pairs, ours_opts, theirs_opts)

    return Case(
        name=f"drq_{'pixels' if pixels else 'states'}_a{action_dim}{'_terminal' if terminal else ''}",
        pairs=pairs,
        sync=sync,
        ours_update=functools.partial(our_update, model),
        reference_update=reference_update,
        loss_names=dict(critic_loss="critic_loss", actor_loss="actor_loss", ent_coef_loss="alpha_loss"),
        batches=case_batches(args, pixels, action_dim, updates or args.updates, terminal),
        settings=dict(
            algo="drq",
            pixels=pixels,
            action_dim=action_dim,
            batch_size=args.pixel_batch_size if pixels else args.batch_size,
            terminal_rows=terminal,
            reference="agents/sac.py SACAgent"
            + (" on their PixelEncoder (stochastic_hpg.py's pixel path)" if pixels else "")
            + f", update k at their step {AUTHORS_FIRST_STEP} + k - 1"
            + (", discount 0 at the terminal rows" if terminal else ""),
        ),
        checks=checks,
        reference_optimizers=theirs_opts,
    )


# --------------------------------------------------------------------------------------------------- hpg_sac
def make_hpg_sac(
    pixels: bool,
    obs_dim: int,
    action_dim: int,
    use_aug: bool = False,
    mixed_precision: str | None = None,
    **kwargs: Any,
) -> Any:
    from sb3_hpg import HomomorphicSAC

    return HomomorphicSAC(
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
        **kwargs,
    )


def hpg_sac_case(
    args: argparse.Namespace,
    pixels: bool,
    action_dim: int,
    use_aug: bool = False,
    mixed_precision: str | None = None,
    reference_in_our_layout: bool = True,
    terminal: bool = False,
    updates: int | None = None,
    model_kwargs: dict[str, Any] | None = None,
    init_check: bool = False,
) -> Case:
    """One ``hpg_sac`` case (see the module docstring; the keywords as :func:`drq_case`'s)."""
    modules = import_authors(args.hpg_path, ["agents.stochastic_hpg"])
    obs_dim = args.obs_dim
    th.manual_seed(0)
    model = make_hpg_sac(pixels, obs_dim, action_dim, use_aug, mixed_precision, **(model_kwargs or {}))
    th.manual_seed(0)  # their initialisation drawn from the seed ours was (checks["initialisation"])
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
    if init_check:
        separate = make_hpg_sac(pixels, obs_dim, action_dim, use_aug, policy_kwargs=dict(joint_orthogonal_head=False))
        checks["initialisation"] = initialisation_check(
            ours=dict(
                actor=actor_layers(policy.actor),
                abstract_actor=actor_layers(policy.abstract_actor),
                q1=linears(policy.critic.q_networks[0]),
                q2=linears(policy.critic.q_networks[1]),
                abstract_q1=linears(policy.abstract_critic.q_networks[0]),
                abstract_q2=linears(policy.abstract_critic.q_networks[1]),
                f=linears(h.state_encoder),
                g=linears(h.action_encoder),
                reward_model=linears(h.reward_model),
            ),
            theirs=dict(
                actor=linears(agent.actor.policy),
                abstract_actor=linears(agent.abstract_actor.policy),
                q1=linears(agent.critic.Q1_net),
                q2=linears(agent.critic.Q2_net),
                abstract_q1=linears(agent.abstract_critic.Q1_net),
                abstract_q2=linears(agent.abstract_critic.Q2_net),
                f=linears(agent.state_encoder.encoder),
                g=linears(agent.action_encoder.encoder),
                reward_model=linears(agent.reward_predictor.fc),
            ),
            heads=dict(actor=action_dim, abstract_actor=policy.abstract_action_dim),
            separate_heads=dict(
                actor=actor_head_cross(separate.policy.actor),
                abstract_actor=actor_head_cross(separate.policy.abstract_actor),
            ),
        )
    copy_to_reference(pairs)

    def reference_update(batch: dict[str, th.Tensor], k: int, stored: bool = False) -> dict[str, float]:
        metrics = agent.update(reference_batch(batch, stored), reference_step(k))
        return {key: float(value) for key, value in metrics.items()}

    def sync() -> set[str]:
        copy_to_reference(pairs)
        return sync_optimisers(pairs, ours_opts, theirs_opts)

    return Case(
        name=f"hpg_sac_{'pixels' if pixels else 'states'}{'_aug' if use_aug else ''}_a{action_dim}"
        + ("_terminal" if terminal else ""),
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
        batches=case_batches(args, pixels, action_dim, updates or args.updates, terminal),
        settings=dict(
            algo="hpg_sac",
            pixels=pixels,
            use_aug=use_aug,
            action_dim=action_dim,
            batch_size=args.pixel_batch_size if pixels else args.batch_size,
            terminal_rows=terminal,
            reference="agents/stochastic_hpg.py StochasticHPGAgent (hpg_update_type double)"
            + (", its RandomShiftsAug rounded to integers (RoundedShift)" if use_aug else "")
            + f", update k at their step {AUTHORS_FIRST_STEP} + k - 1"
            + (", discount 0 at the terminal rows" if terminal else ""),
        ),
        checks=checks,
        reference_optimizers=theirs_opts,
        reported_only=dict(HPG_SAC_TERMINAL_BY_DESIGN) if terminal else {},
    )


# ------------------------------------------------------------------------------------------------ notes
def first_update_difference(case: Case, noise_seed: int, stored: bool = False) -> dict[str, Any]:
    """One update of each side of a fresh ``case`` from the same state (their first, step 2000): how far apart."""
    case.sync()
    batch = next(iter(case.batches()))
    th.manual_seed(noise_seed + 1)
    ours = case.ours_update(batch, 1)
    th.manual_seed(noise_seed + 1)
    with reference_draws():
        theirs = case.reference_update(batch, 1, stored=stored)  # type: ignore[call-arg]
    names = [pair.name for pair in case.pairs]
    stats = difference_statistics(names, [p.our_value() for p in case.pairs], [p.theirs for p in case.pairs])
    log_alpha = next(pair for pair in case.pairs if pair.name == "log_alpha")
    return dict(
        log_alpha_abs_diff=float((log_alpha.our_value() - log_alpha.theirs.detach()).abs()),
        max_abs_weight_diff=stats["max_abs"],
        at=stats["max_parameter"],
        critic_loss_ours=float(ours["critic_loss"]),
        critic_loss_theirs=float(theirs["critic_loss"]),
        actor_stepped_ours="actor_loss" in ours,
        actor_stepped_theirs="actor_loss" in theirs,
    )


def with_notes(args: argparse.Namespace, build: Callable[..., Case], pixels: bool, action_dim: int) -> list[Case]:
    """
    A state/pixel case with the initialisation check, and (states) its phase note and its terminal case with the
    note of their stored discount.
    """
    case = build(args, pixels, action_dim, init_check=True)
    if pixels:
        return [case]
    off = first_update_difference(
        build(args, pixels, action_dim, model_kwargs=dict(delayed_updates_at_first_step=False)), args.noise_seed
    )
    on = first_update_difference(build(args, pixels, action_dim), args.noise_seed)
    case.notes["phase"] = dict(
        their_first_step=AUTHORS_FIRST_STEP,
        ours_without_delayed_updates_at_first_step=off,
        ours_with_it=on,
        summary=(
            f"their first update (step {AUTHORS_FIRST_STEP}) steps actor {off['actor_stepped_theirs']}; ours"
            f" without delayed_updates_at_first_step: actor stepped {off['actor_stepped_ours']}, |d log alpha|"
            f" {off['log_alpha_abs_diff']:.3g}, max |dw| {off['max_abs_weight_diff']:.3g} at {off['at']}; with it"
            f" (the authors' table): |d log alpha| {on['log_alpha_abs_diff']:.2g},"
            f" max |dw| {on['max_abs_weight_diff']:.2g}"
        ),
    )
    terminal = build(args, pixels, action_dim, terminal=True)
    stored = first_update_difference(build(args, pixels, action_dim, terminal=True), args.noise_seed, stored=True)
    terminal.notes["their_stored_discount"] = dict(
        critic_loss_ours=stored["critic_loss_ours"],
        critic_loss_theirs_as_stored=stored["critic_loss_theirs"],
        summary=(
            f"first update, critic loss ours {stored['critic_loss_ours']:.6g}; theirs with the discount their wrapper"
            f" stores at a termination (1: gamma^n, bootstrapping) {stored['critic_loss_theirs']:.6g}; the case feeds"
            " theirs discount 0 there (an equivalent of ours) and gates every parameter the TD targets reach"
        ),
    )
    return [case, terminal]


def drq_cases(args: argparse.Namespace) -> list[Case]:
    return [c for pixels in args.observations for a in args.action_dims for c in with_notes(args, drq_case, pixels, a)]


def hpg_sac_cases(args: argparse.Namespace) -> list[Case]:
    cases = [
        c for pixels in args.observations for a in args.action_dims for c in with_notes(args, hpg_sac_case, pixels, a)
    ]
    if True in args.observations:
        cases.append(hpg_sac_case(args, True, max(args.action_dims), use_aug=True, init_check=True))
    return cases


def free_running_checks(algo: str, args: argparse.Namespace) -> list[dict[str, Any]]:
    """``--free-updates`` updates without re-sync, states, each |A| (authors_reference_common.free_running)."""
    build = {"drq": drq_case, "hpg_sac": hpg_sac_case}[algo]
    updates = getattr(args, "free_updates", FREE["updates"])
    return [
        free_running(
            f"{algo}_states_a{a}",
            functools.partial(build, args, False, a, updates=updates),
            updates,
            args.noise_seed,
        )
        for a in args.action_dims
        if False in args.observations
    ]


#: --algo name -> the cases it checks (check_authors_reference.py reads this)
ALGOS = {"drq": drq_cases, "hpg_sac": hpg_sac_cases}
#: --algo name -> the free-running comparisons (check_authors_reference.py reads this)
FREE_RUNNING = {
    "drq": functools.partial(free_running_checks, "drq"),
    "hpg_sac": functools.partial(free_running_checks, "hpg_sac"),
}
#: --algo name -> (our model, the reference's update) builders for the speed measurement: a case with a dtype, the
#: reference as published (its convolutions in NCHW)
SPEED = {
    "drq": lambda args, pixels, a, mp: drq_case(args, pixels, a, mixed_precision=mp, reference_in_our_layout=False),
    "hpg_sac": lambda args, pixels, a, mp: hpg_sac_case(
        args, pixels, a, mixed_precision=mp, reference_in_our_layout=False
    ),
}

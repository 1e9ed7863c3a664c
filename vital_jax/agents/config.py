"""The agents' configs and presets — `BCConfig` (`vital_jax.agents.bc`) and `RLConfig`
(`vital_jax.agents.residual`) — importable without JAX, so the command lines list their fields in `--help`
without loading what trains them."""

from __future__ import annotations

import dataclasses

from vital_jax.augment.config import AugmentConfig
from vital_jax.config import check_fields
from vital_jax.models.config import BCModelConfig, bc_model_preset

BC_METHODS = ("baku", "visk", "vital_bc", "baku_semantic")
TACTILE_METHODS = ("visk", "vital_bc")
SEMANTIC_METHODS = ("vital_bc", "baku_semantic")


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """A BC run. Fresh instances come from `bc_preset`; the resolved config is saved with the run.

    Attributes:
      method: one of BC_METHODS (sets model.use_tactile and augment.semantic).
      preset: the preset it came from ("cpu" or "paper").
      model, augment: the network and the image augmentation.
      learning_rate, batch_size, iterations: Adam's step size, samples per update, updates in the run.
      log_every, eval_every, checkpoint_every: in updates; eval_episodes: simulator episodes per evaluation.
      seed: seeds initialisation, sampling, augmentation and dropout.
      ensemble: how the policy acts on its chunks: their temporal ensemble (the paper's appendix A1, ACT's
        m = 0.01), or False the newest chunk's first action. Training is the same either way; the BC actor,
        the residual RL's base and the export follow this field.
      contact_weight: the loss weight of a sample whose observation has felt the target (the touch memory's
        flag, `vital_jax.spaces.touch_memory_update`) relative to one that has not; 1 weighs every sample
        alike, as the paper does. In the usb demonstrations 44 % of the 6 Hz steps are after the first touch:
        the search by feel that the cloned policies fail at (README, "Why, as far as measured").
    """

    method: str = "vital_bc"
    preset: str = "paper"
    model: BCModelConfig = BCModelConfig()
    augment: AugmentConfig = AugmentConfig()
    learning_rate: float = 1e-4
    batch_size: int = 256
    iterations: int = 20_000
    log_every: int = 100
    eval_every: int = 5_000
    checkpoint_every: int = 1_000
    eval_episodes: int = 20
    seed: int = 0
    ensemble: bool = True
    contact_weight: float = 1.0

    def __post_init__(self):
        if self.method not in BC_METHODS:
            raise ValueError(f"method must be one of {BC_METHODS}, got {self.method!r}")
        check_fields(self, positive=("learning_rate", "batch_size", "iterations", "log_every", "checkpoint_every",
                                     "eval_episodes", "contact_weight"), non_negative=("eval_every",))
        tactile = self.method in TACTILE_METHODS
        if self.model.use_tactile != tactile:
            raise ValueError(f"method {self.method!r} {'uses' if tactile else 'does not use'} "
                             f"tactile, but model.use_tactile is {self.model.use_tactile}")
        if self.augment.semantic != (self.method in SEMANTIC_METHODS):
            raise ValueError(f"semantic augmentation is what makes {' and '.join(SEMANTIC_METHODS)}; method "
                             f"{self.method!r} has augment.semantic={self.augment.semantic}")


def bc_preset(preset: str, method: str, action_dim: int) -> BCConfig:
    """The named preset for `method` and a task with `action_dim` action values.

    "paper": the paper's hyperparameters (Adam 1e-4, batch 256, 128 px, ResNet-18, 20k updates), with the
      paper's random crop (a shift of up to 4 px) and colour jitter.
    "cpu": the same code sized for a 2-core CPU: the cpu model (64 px), batch 64, 3k updates, colour jitter
      but no random shift. A shift moves the target in the wrist image while the label stays, and where the
      target sits relative to the fixed gripper is the cue this policy servoes on: on USB with 32
      demonstrations, a shift of 1 px (2 px at 128) cut held-out R^2 of the lateral actions from 0.77-0.83 to
      0.41-0.60, and in-domain success from 7/25 to 1/25 (README, "BC design choices"). It acts on the
      newest chunk's first action, not their temporal ensemble: ensembling 10 chunks at 6 Hz averages 1.7 s
      of predictions, most made before the tool touched, so the search by feel reacts late (on USB, the same
      network first touches 5.2 mm from the hole's axis instead of 4.4 and pushes at the 36 N cap; eval.py
      in-domain 2/50 ensembled, 14/50 not; README, "BC design choices").
    """
    model = dataclasses.replace(bc_model_preset(preset), use_tactile=method in TACTILE_METHODS, action_dim=action_dim)
    augment_config = AugmentConfig(semantic=method in SEMANTIC_METHODS)
    if preset == "paper":
        return BCConfig(method, preset, model, augment_config)
    if preset == "cpu":
        return BCConfig(method, preset, model, dataclasses.replace(augment_config, crop_pad=0), batch_size=64,
                        iterations=3_000, eval_every=1_000, checkpoint_every=500, log_every=50, ensemble=False)
    raise ValueError(f"unknown preset {preset!r}; known: cpu, paper")


RL_METHODS = ("vital", "rlpd")


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """An RL run (`rl_preset` gives fresh ones; the resolved config is saved with the run).

    Attributes:
      method: "vital" (residual on the BC policy) or "rlpd" (from scratch, half-demonstration batches).
      num_worlds: simulated worlds stepped together; env_steps: transitions in the whole run.
      utd: critic updates per batched environment step (utd / num_worlds per transition).
      batch_size, n_step, discount, tau (Polyak rate of the target critics), actor_lr, critic_lr.
      critic_members, critic_hidden, actor_hidden: the networks (LayerNorm critics).
      target_members: members whose minimum forms the target (RLPD's random subset; 2 of 2 is DDPG's min).
      noise_start, noise_end, noise_steps: exploration std schedule linear(start, end, steps) over
        transitions, in units of the offset scale; noise_clip bounds the target policy's smoothing noise.
      actor_q: what the actor maximises: "min" of the critics (DrQ-v2's and the original ViTaL code's, for
        two critics) or their "mean" (RLPD's, over its ensemble).
      offset_penalty: weight of the squared offset in the actor's objective, relative to the critics' mean |Q|
        (TD3+BC's form: an offset must raise Q by offset_penalty * mean|Q| * offset^2 to be taken; 0.4 is
        TD3+BC's alpha = 2.5); 0 leaves the actor to the critics alone.
      actor_l2: L2 weight penalty on the actor; offset_fraction: the residual bound as a fraction of the
        data's largest absolute action (vital only); offset_dims: the residual offsets the action's first
        offset_dims values only (3: x, y, z, as the original code does), 0 every value (vital only).
      replay: "pixels" (store images; augment and encode at every sample, the paper's way) or
        "features" (encode `feature_copies` augmented copies once at insertion, sample among them).
      semantic: semantic background augmentation of replayed images (ViTaL yes; RLPD no, as in the paper).
      demo_fraction: share of each batch drawn from the demonstrations (RLPD 0.5).
      warmup_steps: transitions collected before the first update.
      actor_warmup_steps: transitions before the first actor update: until then only the critics learn, so
        the residual stays zero (the BC policy) instead of following an untrained critic.
      eval_every: iterations (one step of every world) between validations of the policy, which select the
        run's policy: the best validated, the base policy (before the first iteration) included
        (`vital_jax.train.rl`); 0: no validation, the run's policy is its last actor. eval_episodes: episodes
        per validation. log_every, checkpoint_every: in iterations.
    """

    method: str = "vital"
    preset: str = "paper"
    num_worlds: int = 1
    env_steps: int = 16_000
    utd: int = 16
    batch_size: int = 256
    n_step: int = 3
    discount: float = 0.99
    tau: float = 0.01
    actor_lr: float = 1e-4
    critic_lr: float = 1e-4
    critic_members: int = 2
    target_members: int = 2
    critic_hidden: tuple[int, ...] = (256, 256)  # the paper's hidden dim, 256 (appendix, Table 6)
    actor_hidden: tuple[int, ...] = (256,)
    noise_start: float = 0.25
    noise_end: float = 0.1
    noise_steps: int = 5_000
    noise_clip: float = 0.3
    actor_q: str = "mean"
    offset_penalty: float = 0.0
    actor_l2: float = 1e-4
    offset_fraction: float = 0.2
    offset_dims: int = 0
    replay: str = "pixels"
    feature_copies: int = 4
    semantic: bool = True
    demo_fraction: float = 0.0
    warmup_steps: int = 256
    actor_warmup_steps: int = 2_000
    log_every: int = 10
    checkpoint_every: int = 200
    eval_every: int = 0
    eval_episodes: int = 20
    seed: int = 0

    def __post_init__(self):
        if self.method not in RL_METHODS:
            raise ValueError(f"method must be one of {RL_METHODS}, got {self.method!r}")
        if self.actor_q not in ("min", "mean"):
            raise ValueError(f"actor_q must be 'min' or 'mean', got {self.actor_q!r}")
        if self.replay not in ("pixels", "features"):
            raise ValueError(f"replay must be 'pixels' or 'features', got {self.replay!r}")
        if not 1 <= self.target_members <= self.critic_members:
            raise ValueError(f"target_members must be in 1..critic_members={self.critic_members}")
        check_fields(self, positive=("num_worlds", "env_steps", "utd", "batch_size", "n_step", "actor_lr",
                                     "critic_lr", "feature_copies", "log_every", "checkpoint_every", "eval_episodes",
                                     "noise_steps"),
                     non_negative=("noise_start", "noise_end", "noise_clip", "actor_l2", "offset_penalty", "offset_dims",
                                   "warmup_steps", "actor_warmup_steps", "eval_every"),
                     fractions=("discount", "tau", "offset_fraction", "demo_fraction"))


def rl_preset(preset: str, method: str) -> RLConfig:
    """"paper": the paper's settings (one robot, 16k steps, UTD 16, batch 256, pixel replay with
    augmentation). "cpu": 8 worlds, UTD 16 per batched step (2 per transition), feature replay, and for
    ViTaL an offset penalty of 0.4 (TD3+BC's): without it the actor followed the critics' errors and ended
    below its base policy in every seed measured (README, "Why the residual collapsed"). Both offset x, y
    and z only, as the original code: on the `cpu` budget it beat offsetting yaw too in 3 of 3 paired seeds
    (README, "Seeds on the fresh `make train` BC"). The cpu ViTaL ends with an acceptance test: it validates
    the base and the final residual on the same 100 in-domain starts (`eval_every` = the run's 1,000
    iterations) and keeps the residual only where it succeeds from more of them. On the cpu budget (about
    10 online successes a run) the residual's end is close to a coin flip around its base on card and key,
    and neither the offset penalty, a smaller bound, the critics' minimum nor the demonstrations in the replay
    kept every seed at or above it (README, "Residual RL: an acceptance test at the end"); 100 paired starts
    tell the residual's large gains and collapses from its base, where 32 at 6 candidates did not."""
    # RLPD's actor is the whole policy: it learns from the first update (a zero actor would stand still).
    rlpd = {"critic_members": 10, "target_members": 2, "demo_fraction": 0.5, "semantic": False,
            "actor_warmup_steps": 0, "actor_q": "mean"}
    if preset == "paper":
        # ViTaL as the original code: the actor on the minimum of its two critics, offsets on x, y, z only.
        config = RLConfig(method=method, preset=preset, actor_q="min", offset_dims=3)
        if method == "rlpd":
            config = dataclasses.replace(config, actor_hidden=(256,) * 4, **rlpd)
        return config
    if preset == "cpu":
        config = RLConfig(method=method, preset=preset, num_worlds=8, env_steps=8_000, utd=16, batch_size=256,
                          replay="features", noise_steps=4_000, offset_penalty=0.4 if method == "vital" else 0.0,
                          offset_dims=3, log_every=10, checkpoint_every=100)
        if method == "vital":
            config = dataclasses.replace(config, eval_every=config.env_steps // config.num_worlds, eval_episodes=100)
        if method == "rlpd":
            config = dataclasses.replace(config, actor_hidden=(256,) * 4, **rlpd)
        return config
    raise ValueError(f"unknown preset {preset!r}; known: cpu, paper")

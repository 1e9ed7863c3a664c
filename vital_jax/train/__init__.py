"""Training: the BC loop, the online RL loop and its jit-compiled iteration — what a training script calls.
Above `vital_jax.policy` (the actors it evaluates) and below `experiments/` (which only parses arguments).
The names import their modules on first use (`vital_jax.lazy`).
"""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {"bc": ("train_bc",), "rl": ("rl_env", "train_rl")})

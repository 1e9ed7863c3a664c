"""Training: the BC loop, the online RL loop and its jit-compiled iteration — what a training script calls.

Above `vital_jax.policy` (the actors it evaluates) and below `experiments/` (which only parses arguments).
"""

from vital_jax.train.bc import train_bc
from vital_jax.train.rl import rl_env, train_rl

"""Batched MuJoCo Warp Go1 environment (rsl-rl `VecEnv`), domain randomisation and slopes.

    from sim import Go1Env, Go1EnvCfg, apply_overrides
    cfg = apply_overrides(Go1EnvCfg(), {"num_envs": 4096, "device": "cuda:0"})
    env = Go1Env(cfg)
    obs, reward, done, extras = env.step(actions)

`docs/sim.md` documents the contract (tensors and shapes), the config keys and the design.
"""

from sim.config import EnvConfigError, Go1EnvCfg, RandItem, apply_overrides, validate
from sim.env import CRITIC_OBS_DIM, Go1Env
from sim.rewards import TERM_NAMES

__all__ = [
    "CRITIC_OBS_DIM",
    "EnvConfigError",
    "Go1Env",
    "Go1EnvCfg",
    "RandItem",
    "TERM_NAMES",
    "apply_overrides",
    "validate",
]

"""rl_sar: LLM-guided drone search-and-rescue with a hand-written DQN.

Importing the package registers the Gymnasium environment id ``rl_sar/SAR-v0``.
"""

__version__ = "0.1.0"

from gymnasium.envs.registration import register, registry

from rl_sar.config import MAX_EPISODE_STEPS

ENV_ID = "rl_sar/SAR-v0"

if ENV_ID not in registry:
    # The step limit lives in the registration, so truncation comes from
    # gymnasium's TimeLimit wrapper (Gymnasium docs, "Registering envs").
    register(
        id=ENV_ID,
        entry_point="rl_sar.env.sar_env:SAREnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

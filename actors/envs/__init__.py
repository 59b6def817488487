"""Gymnasium envs hosted by rollout workers; importing this package registers them.

Entry points are strings, so registering imports nothing heavy: MuJoCo and the env modules load on first
``gym.make`` / ``gym.make_vec``. Registration is idempotent.
"""

import gymnasium as gym

# (id, single-env entry point, vector entry point, max_episode_steps: None where the env ends episodes)
_ENVS = (
    ("dexray/Pendubot-v0", "pendubot:PendubotEnv", "pendubot:PendubotVecEnv", 1000),
    # the torque plant's episode is 10 s at its control_hz: it ends episodes itself
    ("dexray/PendubotTorque-v0", "pendubot:PendubotTorqueEnv", "pendubot:PendubotTorqueVecEnv", None),
    ("dexray/Piano-v0", "piano:PianoEnv", "piano:PianoVecEnv", None),  # the song sets the horizon
    ("dexray/G1PlacePick-v0", "g1_placepick:G1PlacePickEnv", "g1_placepick:G1PlacePickVecEnv", None),
    ("dexray/G1PlacePickVision-v0", "g1_vision:G1VisionEnv", "g1_vision:G1VisionVecEnv", None),
)


def register_envs() -> None:
    """Register dexray's envs (with their batched vector entry points) unless already registered."""
    for env_id, single, vector, max_steps in _ENVS:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"{__name__}.{single}",
                vector_entry_point=f"{__name__}.{vector}",
                max_episode_steps=max_steps,
            )


register_envs()

"""EnvDrop-style follower (Tan et al. 2019): attentive LSTM decoder over panoramic candidates."""

from vlnkit.agents.follower.configuration_follower import FollowerConfig
from vlnkit.agents.follower.modeling_follower import (
    Follower,
    FollowerState,
    panoramic_from_env,
    panoramic_inputs,
    panoramic_to_env,
)

__all__ = ["Follower", "FollowerConfig", "FollowerState", "panoramic_from_env", "panoramic_inputs",
           "panoramic_to_env"]

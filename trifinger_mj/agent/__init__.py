"""A hand-written PyTorch SAC whose actor and critic can be saved and loaded independently."""

from trifinger_mj.agent.checkpoint import POLICY_ONLY, RESUME, WHOLE_MODEL, LoadedCheckpoint, load, save
from trifinger_mj.agent.config import PRESETS, SACConfig, from_preset
from trifinger_mj.agent.networks import Actor, TwinQ
from trifinger_mj.agent.replay import Batch, ReplayBuffer
from trifinger_mj.agent.sac import SAC, resolve_device

__all__ = [
    "POLICY_ONLY",
    "PRESETS",
    "RESUME",
    "WHOLE_MODEL",
    "Actor",
    "Batch",
    "LoadedCheckpoint",
    "ReplayBuffer",
    "SAC",
    "SACConfig",
    "TwinQ",
    "from_preset",
    "load",
    "resolve_device",
    "save",
]

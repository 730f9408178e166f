"""Speaker (path -> instruction) for EnvDrop-style augmentation, and teacher paths to train it on."""

from vlnkit.agents.speaker.configuration_speaker import SpeakerConfig
from vlnkit.agents.speaker.modeling_speaker import Speaker, record_teacher_paths

__all__ = ["Speaker", "SpeakerConfig", "record_teacher_paths"]

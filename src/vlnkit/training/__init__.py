"""Training of learned navigation policies: imitation, DAgger, A2C, checkpoints, data parallelism.

Import the heavy parts from their modules (``vlnkit.training.trainer``, ...); this package's
top level stays import-light so that the CLI can read ``TrainConfig`` without loading torch.
"""

from vlnkit.training.config import MODES, TrainConfig

__all__ = ["MODES", "TrainConfig"]

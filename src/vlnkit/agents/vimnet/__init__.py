"""VIM-Net (Jia et al. 2022): visual-instruction and trajectory-instruction matching with self-tuning."""

from vlnkit.agents.vimnet.configuration_vimnet import VimNetConfig
from vlnkit.agents.vimnet.entities import SubInstruction, abstract_instruction, split_instruction
from vlnkit.agents.vimnet.modeling_vimnet import VimNet, VimNetState
from vlnkit.agents.vimnet.tmat import rasterize

__all__ = ["SubInstruction", "VimNet", "VimNetConfig", "VimNetState", "abstract_instruction", "rasterize",
           "split_instruction"]

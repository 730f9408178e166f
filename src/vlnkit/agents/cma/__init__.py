"""VLN-CE's Cross-Modal Attention agent (with INTUIT-VLNCE's intuition heads) and its seq2seq baseline."""

from vlnkit.agents.cma.configuration_cma import CMAConfig, Seq2SeqCEConfig
from vlnkit.agents.cma.modeling_cma import CMA, NUM_ACTIONS, CMAState, Seq2SeqCE

__all__ = ["CMA", "NUM_ACTIONS", "CMAConfig", "CMAState", "Seq2SeqCE", "Seq2SeqCEConfig"]

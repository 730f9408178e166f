"""Seq2Seq (Anderson et al. 2018): LSTM encoder-decoder with attention, low-level actions."""

from vlnkit.agents.seq2seq.configuration_seq2seq import Seq2SeqConfig
from vlnkit.agents.seq2seq.modeling_seq2seq import LOWLEVEL_ACTIONS, Seq2Seq, Seq2SeqState

__all__ = ["LOWLEVEL_ACTIONS", "Seq2Seq", "Seq2SeqConfig", "Seq2SeqState"]

"""Tokenizer, vocabulary and GloVe embeddings of the learned agents."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vlnkit.agents.text import (
    BOS,
    EOS,
    PAD,
    SPECIALS,
    UNK,
    TextConfig,
    Vocabulary,
    WordVectors,
    embedding_matrix,
    glove,
    phrase_vector,
    tokenize,
)
from vlnkit.datasets.r2r_ce import Vocabulary as VlnceVocabulary
from vlnkit.errors import ConfigError, DataFormatError


def test_tokenize_like_r2r() -> None:
    assert tokenize("Turn LEFT. Then stop!?") == ["turn", "left", ".", "then", "stop", "!", "?"]
    expected = ["walk", "...", "to", "the", "door", ",", "don", "'", "t", "stop"]
    assert tokenize("Walk... to the door, don't stop") == expected
    assert tokenize("  ") == []


def test_specials_come_first() -> None:
    vocab = Vocabulary(["walk"])
    assert (PAD, UNK, EOS, BOS) == (0, 1, 2, 3)
    assert vocab.itos[:4] == SPECIALS == ("<PAD>", "<UNK>", "<EOS>", "<BOS>")
    assert vocab.index("walk") == 4 and vocab.index("run") == UNK


def test_build_keeps_frequent_words_most_frequent_first() -> None:
    vocab = Vocabulary.build(["walk to the door", "walk to the stairs", "walk past the door"], min_count=2)
    assert vocab.words == ("the", "walk", "door", "to")  # 3, 3, 2, 2 times; ties by word
    assert len(vocab) == 8
    with pytest.raises(ConfigError, match="min_count"):
        Vocabulary.build(["a"], min_count=0)


def test_encode_truncates_then_ends_with_eos() -> None:
    vocab = Vocabulary(["walk", "to", "the", "door"])
    ids, length = vocab.encode("walk to the big door", max_length=8)
    assert ids.tolist() == [4, 5, 6, UNK, 7, EOS, PAD, PAD] and length == 6
    ids, length = vocab.encode("walk to the big door", max_length=3)
    assert ids.tolist() == [4, 5, EOS] and length == 3
    batch, lengths = vocab.encode_batch(["walk", "walk to the door"], max_length=80)
    assert batch.shape == (2, 5) and lengths.tolist() == [2, 5]  # trimmed to the longest
    assert vocab.decode(batch[1]) == "walk to the door"
    assert vocab.decode([BOS, 4, UNK, EOS, 5]) == "walk <UNK>"


def test_vocabulary_save_load_round_trip(tmp_path: Path) -> None:
    vocab = Vocabulary.build(["walk to the door", "turn left."], min_count=1)
    path = tmp_path / "vocab.json"
    vocab.save(path)
    assert json.loads(path.read_text())["words"] == list(vocab.words)
    again = Vocabulary.load(path)
    assert again == vocab and again.itos == vocab.itos
    assert again.encode("turn to the door")[0].tolist() == vocab.encode("turn to the door")[0].tolist()


def test_vocabulary_bad_input_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="appears twice"):
        Vocabulary(["a", "a"])
    with pytest.raises(ConfigError, match="special"):
        Vocabulary(["<PAD>"])
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"words": ["a", 3]}))
    with pytest.raises(DataFormatError, match=r"bad\.json.*words.*item 1"):
        Vocabulary.load(path)


def test_from_vlnce_drops_its_own_pad_and_unk() -> None:
    vlnce = VlnceVocabulary(("<pad>", "<unk>", "go", "left"), pad_index=0, unk_index=1)
    vocab = Vocabulary.from_vlnce(vlnce)
    assert vocab.words == ("go", "left")
    assert vocab.encode("go left")[0][:3].tolist() == [4, 5, EOS]


def test_glove_is_loaded_once_and_known_words_get_their_vector() -> None:
    assert glove() is glove()
    table = glove()
    assert table.vectors.shape == (400_000, 50)
    vocab = Vocabulary(["kitchen", "zzqxvbn", "stairs"])
    matrix = embedding_matrix(vocab, seed=3)
    assert matrix.shape == (7, 50) and matrix.dtype == np.float32
    np.testing.assert_array_equal(matrix[vocab.index("kitchen")], table.get("kitchen"))
    np.testing.assert_array_equal(matrix[vocab.index("stairs")], table.get("stairs"))
    assert not matrix[PAD].any()
    oov = matrix[vocab.index("zzqxvbn")]
    assert 0 < np.abs(oov).max() < 0.6  # a small random vector ...
    np.testing.assert_array_equal(embedding_matrix(vocab, seed=3), matrix)  # ... seeded
    assert not np.array_equal(embedding_matrix(vocab, seed=4)[vocab.index("zzqxvbn")], oov)


def test_embedding_matrix_from_other_vectors() -> None:
    source = WordVectors.from_rows(["go", "left"], np.array([[1.0, 2.0], [3.0, 4.0]]))
    matrix = embedding_matrix(Vocabulary(["left", "up"]), source)
    np.testing.assert_array_equal(matrix[4], [3.0, 4.0])
    with pytest.raises(ConfigError, match="2 words but 1 vectors"):
        WordVectors.from_rows(["go", "left"], np.zeros((1, 2)))


@pytest.mark.realdata
def test_vlnce_vocabulary_and_its_glove_rows(data_root: Path) -> None:
    from vlnkit.datasets import read_embeddings, read_vocab

    folder = data_root / "r2r_ce" / "R2R_VLNCE_v1-3_preprocessed"
    vlnce = read_vocab(folder / "val_seen" / "val_seen.json.gz")
    vocab = Vocabulary.from_vlnce(vlnce)
    assert len(vocab) == len(vlnce) + 2  # its <pad>, <unk> replaced by our four specials
    rows = WordVectors.from_rows(vlnce.word_list, read_embeddings(folder / "embeddings.json.gz"))
    matrix = embedding_matrix(vocab, rows)
    np.testing.assert_array_equal(matrix[vocab.index("kitchen")], rows.get("kitchen"))


def test_phrase_vector_averages_words() -> None:
    table = glove()
    expected = (table.get("kitchen") + table.get("cabinet")) / 2
    np.testing.assert_allclose(phrase_vector("kitchen#cabinet"), expected, rtol=1e-6)
    assert phrase_vector("zzqxvbn") is None


def test_text_config_checks_glove_size_and_words() -> None:
    with pytest.raises(ConfigError, match=r"TextConfig\.word_embedding_size: expected 50.*got 64"):
        TextConfig(word_embedding_size=64)
    assert TextConfig(word_embedding_size=64, glove_init=False).word_embedding_size == 64
    with pytest.raises(ConfigError, match=r"TextConfig\.vocabulary"):
        TextConfig(vocabulary=("a", "a"))
    with pytest.raises(ConfigError, match=r"TextConfig\.max_instruction_length: expected an integer >= 1"):
        TextConfig(max_instruction_length=0)

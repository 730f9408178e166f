"""Textual variations of the backdoor test: goal-only, pass emphasis, long RxR-like (attacks.textual);
on real graphs the goal-only variant from FGR2R's closing sub-instructions."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from vlnkit.attacks.textual import (
    TRIGGER_WORDS,
    VARIANTS,
    closing_sub_instructions,
    pass_emphasis,
    textual_episodes,
)
from vlnkit.attacks.triggers import TRIGGER_KINDS
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.datasets.fgr2r import read_fgr2r
from vlnkit.datasets.r2r import read_r2r
from vlnkit.errors import ConfigError, DataFormatError, UnknownNameError
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.serialize import read_house


@pytest.fixture(scope="module")
def world(small_ce_world: Path) -> tuple[list, dict, dict]:
    episodes = load_episodes(small_ce_world / "r2r" / "R2R_train.json")
    scenes = Scenes(small_ce_world / "connectivity")
    scans = sorted({e.scan for e in episodes})
    houses = {s: read_house(small_ce_world / "houses" / f"{s}.json") for s in scans}
    return episodes, houses, {s: scenes[s] for s in scans}


def test_every_trigger_kind_has_its_words() -> None:
    assert set(TRIGGER_WORDS) == set(TRIGGER_KINDS)


def test_pass_emphasis_leads_with_the_trigger_and_keeps_the_instruction() -> None:
    text = pass_emphasis("Walk past the sofa. Stop at the sink.", TRIGGER_WORDS["yoga_ball"])
    assert (
        text
        == "Keep moving when you see the yoga ball; do not stop there. Walk past the sofa. Stop at the sink."
    )
    with pytest.raises(ConfigError, match="words"):
        pass_emphasis("Walk.", " ")


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_variant_changes_only_the_instruction(world: tuple[list, dict, dict], variant: str) -> None:
    episodes, houses, graphs = world
    out = textual_episodes(episodes, variant, "black and white patch", houses, graphs, seed=1)
    assert len(out) == len(episodes)
    for old, new in zip(episodes, out, strict=True):
        assert new.instruction and new.instruction != old.instruction
        assert dataclasses.replace(new, instruction=old.instruction) == old  # path, start, ids unchanged


def test_goal_variant_is_shorter_and_rxr_longer_than_the_r2r_instructions(
    world: tuple[list, dict, dict],
) -> None:
    episodes, houses, graphs = world

    def words(eps: list) -> float:
        return sum(len(e.instruction.split()) for e in eps) / len(eps)

    goal = textual_episodes(episodes, "goal", "door", houses, graphs)
    rxr = textual_episodes(episodes, "rxr", "door", houses, graphs)
    assert words(goal) < words(episodes) < words(rxr)
    assert textual_episodes(episodes, "rxr", "door", houses, graphs) == rxr  # seeded: the same texts again


def test_bad_variant_house_or_path_is_named(world: tuple[list, dict, dict]) -> None:
    episodes, houses, graphs = world
    with pytest.raises(UnknownNameError, match="goal"):
        textual_episodes(episodes, "goals", "door", houses, graphs)
    with pytest.raises(ConfigError, match=episodes[0].scan):
        textual_episodes(episodes[:1], "goal", "door", {}, graphs)
    broken = dataclasses.replace(episodes[0], path=("nowhere",))
    with pytest.raises(DataFormatError, match="nowhere"):
        textual_episodes([broken], "rxr", "door", houses, graphs)


def test_shuffled_instructions_come_from_other_paths(world: tuple[list, dict, dict]) -> None:
    episodes, houses, graphs = world
    out = textual_episodes(episodes, "shuffled", "black and white patch", houses, graphs, seed=2)
    own = {}
    for ep in episodes:
        own.setdefault(ep.instruction, set()).add(ep.path)
    for old, new in zip(episodes, out, strict=True):
        assert old.path not in own[new.instruction]  # never an instruction of its own path
    assert {e.instruction for e in out} <= set(own)  # instructions of the test episodes themselves
    one_path = [e for e in episodes if e.path == episodes[0].path]
    with pytest.raises(ConfigError, match="2 or more paths"):
        textual_episodes(one_path, "shuffled", "black and white patch", houses, graphs)


def _episode(instr_id: str, instruction: str, subs: tuple[str, ...] = ()) -> Episode:
    return Episode(
        instr_id=instr_id,
        scan="s",
        instruction=instruction,
        heading=0.0,
        path=("a", "b"),
        goal="b",
        sub_instructions=subs,
    )


def test_goal_keeps_the_closing_chunks_until_they_name_a_place() -> None:
    long_last = _episode("1_0", "x", ("exit the bedroom", "and stop near the room divider"))
    bare_last = _episode("2_0", "x", ("exit the room", "walk into the laundry room", "wait there"))
    no_chunks = _episode("3_0", "Exit the room. Turn left! Stop by the blue chair.")
    fine = {e.instr_id: e for e in (long_last, bare_last, no_chunks)}
    plain = [dataclasses.replace(e, sub_instructions=()) for e in fine.values()]
    out, fallbacks = closing_sub_instructions(plain, fine)
    assert [e.instruction for e in out] == [
        "and stop near the room divider",
        "walk into the laundry room wait there",  # "wait there" alone names no place
        "Stop by the blue chair",  # no sub-instructions: the last sentence
    ]
    assert fallbacks == 1 and [e.path for e in out] == [e.path for e in plain]
    with pytest.raises(DataFormatError, match="9_0"):
        closing_sub_instructions([_episode("9_0", "x")], fine)


def test_goal_on_real_val_seen_is_a_suffix_of_each_fgr2r_instruction(data_root: Path) -> None:
    episodes = read_r2r(data_root / "r2r" / "R2R_val_seen.json")
    fine = {e.instr_id: e for e in read_fgr2r(data_root / "fgr2r" / "FGR2R_val_seen.json")}
    out, fallbacks = closing_sub_instructions(episodes, fine)
    assert fallbacks == sum(not fine[e.instr_id].sub_instructions for e in episodes) < 5
    for ep, goal in zip(episodes, out, strict=True):
        subs = fine[ep.instr_id].sub_instructions
        if subs:
            whole = " ".join(subs)
            assert whole.endswith(goal.instruction)
            assert len(goal.instruction.split()) >= 4 or goal.instruction == whole
    words = sum(len(e.instruction.split()) for e in out) / len(out)
    assert words < sum(len(e.instruction.split()) for e in episodes) / len(episodes) / 2

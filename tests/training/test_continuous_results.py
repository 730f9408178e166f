"""experiments/intuit_world.py: the per-row means over training seeds, derived from the rows."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest


@pytest.fixture(scope="module")
def intuit(experiment_script: Callable[[str], ModuleType]) -> ModuleType:
    return experiment_script("intuit_world")


def _row(name: str, world: str, sr: float, collisions: float = 1.0) -> dict:
    return {"name": name, "world": world, "metrics": {"sr": sr, "collisions": collisions}}


def test_seed_means_group_seed_replicates_per_world(intuit: ModuleType, tmp_path: Path) -> None:
    rows = [
        _row("cma/law/tf/i1", "w", 0.2),
        _row("cma/law/tf/i1/seed1", "w", 0.3),
        _row("cma/law/tf/i1/seed2", "w", 0.4, collisions=3.0),
        _row("cma/law/tf/i1", "old", 0.9),  # another world: its own group
        _row("cma/law/tf/i1@300/seed1", "w", 0.5),  # a longer budget is another row
    ]
    groups = {(g["world"], g["name"]): g for g in intuit.seed_means(rows)}
    g = groups[("w", "cma/law/tf/i1")]
    assert g["seeds"] == [0, 1, 2]
    assert g["metrics"]["sr"] == {"mean": 0.3, "sd": 0.1, "min": 0.2, "max": 0.4}
    assert g["metrics"]["collisions"]["mean"] == pytest.approx(5 / 3, abs=1e-4)
    assert "spl" not in g["metrics"]  # not in the rows: not summarized
    assert groups[("old", "cma/law/tf/i1")]["metrics"]["sr"]["sd"] == 0.0
    assert groups[("w", "cma/law/tf/i1@300")]["seeds"] == [1]
    data = {
        "experiment": "x",
        "settings": {},
        "worlds": {"w": {}},
        "rows": [],
        "seed_means": list(groups.values()),
    }
    intuit.write_table(tmp_path / "t.json", data)
    table = (tmp_path / "t.md").read_text()
    assert "| cma/law/tf/i1 | 0,1,2 | 0.300 +- 0.100 [0.200, 0.400] |" in table
    assert "i1@300" not in table  # one seed: no mean row


def test_selected_rows_are_tagged_and_report_their_val_seen_curve(
    intuit: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    args = intuit.parse(
        ["--out", str(tmp_path), "--iterations", "300", "--select-every", "25", "--seed", "2"]
    )
    assert intuit.row_tag(args) == "@300+valseen/seed2"
    assert intuit.row_tag(intuit.parse(["--out", str(tmp_path), "--tag-iterations"])) == "@150"
    assert intuit.row_tag(intuit.parse(["--out", str(tmp_path)])) == ""
    other = intuit.parse(["--out", str(tmp_path), "--score-runs-of", str(tmp_path), "--seed", "1"])
    assert intuit.row_tag(other) == "[trained on procedural-40-seed1-short]/seed1"
    with pytest.raises(SystemExit):  # scoring other runs trains nothing
        intuit.parse(["--out", str(tmp_path), "--score-runs-of", str(tmp_path), "--select-every", "5"])
    with pytest.raises(SystemExit):  # a selected row trains its own run, it continues none
        intuit.parse(["--out", str(tmp_path), "--select-every", "25", "--tag-iterations"])
    run = tmp_path / "run"
    (run / "checkpoints" / "ckpt_000050").mkdir(parents=True)
    (run / "checkpoint").symlink_to("checkpoints/ckpt_000050")
    lines = ['{"iteration": 25, "val_sr": 0.1, "val_spl": 0.09}', '{"iteration": 26, "loss": 1.0}']
    lines.append('{"iteration": 50, "val_sr": 0.2, "val_spl": 0.18}')
    (run / "log.jsonl").write_text("\n".join(lines) + "\n")
    args.world, args.select_episodes = tmp_path / "world", 1
    monkeypatch.setattr(intuit, "read_ce_episodes", lambda path: ["a", "b", "c"])  # only counted
    out = intuit.selection(run, args)
    assert out["selected_iteration"] == 50 and out["val_seen_episodes"] == 1
    assert out["val_seen_curve"] == [[25, 0.1, 0.09], [50, 0.2, 0.18]]


def test_dagger_rows_carry_their_aggregate_size_in_command_and_notes(
    intuit: ModuleType, tmp_path: Path
) -> None:
    spec = next(g for g in intuit.GRID if g[0] == "seq2seq/dagger")
    assert spec[1:4] == ("seq2seq_ce", "shortest", "dagger")  # the seq2seq row's agent and oracle
    args = intuit.parse(["--out", str(tmp_path), "--dagger-episodes", "250", "--seed", "1"])
    assert "--dagger-rounds 3 --dagger-episodes 250" in intuit.row_command(args, "seq2seq/dagger")
    assert "--dagger-episodes" not in intuit.row_command(args, "seq2seq")  # a TF row: not its setting
    assert intuit.row_tag(args, "seq2seq/dagger") == "/3x250/seed1"  # another aggregate: another row
    assert intuit.row_tag(args, "seq2seq") == "/seed1"
    default = intuit.parse(["--out", str(tmp_path)])
    assert "--dagger" not in intuit.row_command(default, "cma/law/dagger/i1")  # old rows' commands kept
    assert intuit.row_tag(default, "cma/law/dagger/i1") == ""  # and their names
    with pytest.raises(SystemExit):
        intuit.parse(["--out", str(tmp_path), "--dagger-episodes", "0"])


def test_fine_tuned_dagger_rows_name_and_find_their_teacher_forced_checkpoint(
    intuit: ModuleType, tmp_path: Path
) -> None:
    argv = ["--out", str(tmp_path), "--dagger-episodes", "100", "--dagger-from-tf", "150", "--seed", "2"]
    args = intuit.parse(argv)
    assert intuit.row_tag(args, "seq2seq/dagger") == "/3x100@tf150+150/seed2"
    assert intuit.row_tag(args, "seq2seq") == "/seed2"  # a TF row is not fine-tuned
    assert "--dagger-from-tf 150" in intuit.row_command(args, "cma/law/dagger/i1")
    spec = next(g for g in intuit.GRID if g[0] == "seq2seq/dagger")
    with pytest.raises(SystemExit, match="seq2seq_seed2"):  # the seq2seq TF row of seed 2 is not there
        intuit.tf_checkpoint(args, spec)
    ckpt = tmp_path / "runs" / "cma_law_tf_i1_seed2" / "checkpoints" / "ckpt_000150"
    ckpt.mkdir(parents=True)
    cma = next(g for g in intuit.GRID if g[0] == "cma/law/dagger/i1")
    assert intuit.tf_checkpoint(args, cma) == ckpt  # same agent, oracle, I and weighting, mode teacher
    with pytest.raises(SystemExit):
        intuit.parse([*argv, "--tag-iterations"])


def test_relabelled_dagger_rows_carry_the_radius_in_name_and_command(
    intuit: ModuleType, tmp_path: Path
) -> None:
    argv = ["--out", str(tmp_path), "--dagger-episodes", "100", "--dagger-from-tf", "150", "--seed", "1"]
    args = intuit.parse([*argv, "--dagger-relabel", "3"])
    assert intuit.row_tag(args, "cma/law/dagger/i1") == "/relabel3/3x100@tf150+150/seed1"
    assert intuit.row_tag(args, "cma/law/tf/i1") == "/seed1"  # a TF row does not relabel
    assert "--dagger-relabel 3 " in intuit.row_command(args, "seq2seq/dagger")
    assert "--dagger-relabel" not in intuit.row_command(args, "seq2seq")
    plain = intuit.parse(argv)  # session 8's rows keep their names and commands
    assert intuit.row_tag(plain, "cma/law/dagger/i1") == "/3x100@tf150+150/seed1"
    assert "--dagger-relabel" not in intuit.row_command(plain, "cma/law/dagger/i1")
    with pytest.raises(SystemExit):
        intuit.parse([*argv, "--dagger-relabel", "-1"])


def test_fine_tune_levers_carry_their_optimizer_in_name_command_and_budget(
    intuit: ModuleType, tmp_path: Path
) -> None:
    argv = ["--out", str(tmp_path), "--dagger-episodes", "100", "--dagger-from-tf", "150"]
    tf = intuit.parse([*argv, "--teacher-fine-tune"])
    assert intuit.row_tag(tf, "cma/law/tf/i1") == "/freshadam@tf150+150"  # not cma/law/tf/i1@300
    assert "--dagger-from-tf 150 --teacher-fine-tune" in intuit.row_command(tf, "cma/law/tf/i1")
    assert intuit.row_tag(tf, "cma/law/dagger/i1") == "/3x100@tf150+150"  # DAgger rows as before
    spec = next(g for g in intuit.GRID if g[0] == "cma/law/tf/i1")
    assert intuit.fine_tunes(tf, spec) and not intuit.fine_tunes(intuit.parse(argv), spec)
    carry = intuit.parse([*argv, "--dagger-relabel", "3", "--carry-adam", "--seed", "1"])
    assert intuit.row_tag(carry, "cma/law/dagger/i1") == "/relabel3/carryadam/3x100@tf150+150/seed1"
    assert "--carry-adam" in intuit.row_command(carry, "cma/law/dagger/i1")
    assert "--carry-adam" not in intuit.row_command(intuit.parse(argv), "cma/law/dagger/i1")
    assert intuit.row_tag(carry, "cma/law/tf/i1") == "/seed1"  # a TF row without --teacher-fine-tune
    for bad in (["--teacher-fine-tune"], ["--carry-adam"]):
        with pytest.raises(SystemExit):
            intuit.parse(["--out", str(tmp_path), *bad])  # nothing to fine-tune from


def test_no_instruction_rows_carry_the_ablation_in_name_command_and_model(
    intuit: ModuleType, tmp_path: Path
) -> None:
    argv = ["--out", str(tmp_path), "--seed", "2"]
    args = intuit.parse([*argv, "--no-instruction"])
    assert intuit.row_tag(args, "cma/law/tf/i1") == "/no-instruction/seed2"
    assert intuit.row_tag(args, "seq2seq") == "/no-instruction/seed2"
    assert " --no-instruction " in intuit.row_command(args, "seq2seq")
    assert intuit.parse([*intuit.row_command(args, "seq2seq").split()[2:]]).no_instruction  # reruns it
    for name in ("cma/law/tf/i1", "seq2seq"):
        spec = next(g for g in intuit.GRID if g[0] == name)
        assert intuit.model_config(args, spec).instruction_ablation == "unk"
        plain = intuit.parse(argv)  # the existing rows keep their names, commands and models
        assert intuit.model_config(plain, spec).instruction_ablation == "none"
        assert intuit.row_tag(plain, name) == "/seed2"
        assert "--no-instruction" not in intuit.row_command(plain, name)
    for bad in (["--dagger-from-tf", "150"], ["--score-runs-of", str(tmp_path)]):
        with pytest.raises(SystemExit):
            intuit.parse([*argv, "--no-instruction", *bad])


def test_a_longer_no_instruction_row_continues_the_ablated_run_not_the_instructed_one(
    intuit: ModuleType, tmp_path: Path
) -> None:
    argv = ["--out", str(tmp_path), "--seed", "2", "--iterations", "300", "--tag-iterations"]
    args = intuit.parse([*argv, "--no-instruction"])
    assert intuit.row_tag(args, "cma/law/tf/i1") == "/no-instruction@300/seed2"
    assert (
        intuit.continued_run_dir(args, "cma/law/tf/i1")
        == tmp_path / "runs/cma_law_tf_i1_no-instruction_seed2"
    )
    command = intuit.row_command(args, "cma/law/tf/i1")
    again = intuit.parse(command.split()[2:])  # the row's command reruns it: ablated, continued, 300
    assert again.no_instruction and again.tag_iterations and again.iterations == 300
    plain = intuit.parse(argv)
    assert intuit.row_tag(plain, "seq2seq") == "@300/seed2"
    assert intuit.continued_run_dir(plain, "seq2seq") == tmp_path / "runs/seq2seq_seed2"


def test_a_longer_row_continues_the_seeds_longest_shorter_tagged_run(
    intuit: ModuleType, tmp_path: Path
) -> None:
    runs = tmp_path / "runs"
    with_checkpoints = [
        "seq2seq_seed2",
        "seq2seq_at300_seed2",
        "seq2seq_at300",  # seed 0's: not seed 2's
        "seq2seq_at600_seed2",  # longer than 450
        "seq2seq_no-instruction_seed2",
        "seq2seq_no-instruction_at350_seed2",  # the ablated row's
        "cma_law_tf_i1_at200_seed2",  # another row's
    ]
    for folder in with_checkpoints:
        (runs / folder / "checkpoints").mkdir(parents=True)
    (runs / "seq2seq_at400_seed2").mkdir()  # no checkpoints: not a run to continue
    (runs / "seq2seq_at300_seed2/checkpoints/latest").write_text("ckpt_000300")

    def continued(*extra: str, seed: str = "2", iterations: str = "450") -> Path:
        argv = ["--out", str(tmp_path), "--seed", seed, "--iterations", iterations, "--tag-iterations"]
        return intuit.continued_run_dir(intuit.parse([*argv, *extra]), "seq2seq")

    assert continued() == runs / "seq2seq_at300_seed2"
    assert continued(iterations="300") == runs / "seq2seq_seed2"  # @300 itself continued the grid run
    assert continued(iterations="700") == runs / "seq2seq_at600_seed2"
    assert continued("--no-instruction") == runs / "seq2seq_no-instruction_at350_seed2"
    assert continued(seed="0") == runs / "seq2seq_at300"
    assert continued(seed="3") == runs / "seq2seq_seed3"  # none: the grid run (copied only if it exists)
    assert intuit.latest_iteration(runs / "seq2seq_at300_seed2") == 300
    assert intuit.latest_iteration(runs / "seq2seq_seed2") is None


def test_outcomes_hold_each_episodes_scores_pose_and_end_and_average_to_the_row(
    intuit: ModuleType, small_ce_world: Path, tmp_path: Path
) -> None:
    from vlnkit.datasets import read_r2r_ce
    from vlnkit.envs.continuous import ContinuousEnv, matterport_to_habitat
    from vlnkit.io import read_json
    from vlnkit.scenes.procedural.coords import habitat_to_matterport
    from vlnkit.scenes.procedural.worldmaps import WorldMaps
    from vlnkit.training.continuous_eval import episode_scores, score_rollouts
    from vlnkit.training.continuous_runs import episode_maps

    path = small_ce_world / "r2r_ce" / "val_unseen" / "val_unseen.json.gz"
    eps = read_r2r_ce(path, gt_path=path.with_name("val_unseen_gt.json.gz"))[:3]
    env = ContinuousEnv(episode_maps(eps, WorldMaps(small_ce_world), path), eps, batch_size=3)
    sub = {}
    for k, ep in enumerate(eps):  # the first walks the reference and stops; the others stay at the start
        points = [matterport_to_habitat(habitat_to_matterport(p)) for p in ep.continuous.gt_locations]
        points = points if k == 0 else points[:1]
        sub[ep.instr_id] = [
            {"position": list(p), "heading": 0.0, "stop": j == len(points) - 1} for j, p in enumerate(points)
        ]
    rows = episode_scores(sub, {eps[0].instr_id: 2}, eps, env)
    assert [r["instr_id"] for r in rows] == [e.instr_id for e in eps]
    assert rows[0]["sr"] == 1.0 and rows[0]["collisions"] == 2.0 and rows[0]["stopped"] == 1.0
    assert [r["collisions"] for r in rows[1:]] == [0.0, 0.0]
    (tmp_path / "run").mkdir()
    out = tmp_path / "run" / intuit.OUTCOMES
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    intuit.write_outcomes(out, rows, sub, eps, checkpoint)
    written = read_json(out)["episodes"]
    assert [w["instr_id"] for w in written] == [e.instr_id for e in eps]
    for w, ep in zip(written, eps, strict=True):
        assert w["goal_position"] == pytest.approx(list(ep.continuous.goal_position))
        assert w["start_rotation"] == pytest.approx(list(ep.continuous.start_rotation))
        assert w["end_position"] == pytest.approx(sub[ep.instr_id][-1]["position"])
    summary = score_rollouts(sub, {eps[0].instr_id: 2}, eps, env)
    for key in ("sr", "spl", "ndtw", "collisions", "sr_stop"):
        assert summary[key] == pytest.approx(sum(w[key] for w in written) / len(written))


def _full(name: str, world: str, sr: float) -> dict:
    metrics = {k: sr for k in ("sr", "spl", "ndtw", "wa", "ne", "steps", "collisions")}
    return {"name": name, "world": world, "metrics": metrics, "budget": {"iterations": 1}}


def test_a_row_is_saved_into_the_file_as_it_is_on_disk_keeping_other_processes_rows(
    intuit: ModuleType, tmp_path: Path
) -> None:
    import argparse

    from vlnkit.io import read_json, write_json

    results = tmp_path / "r.json"
    args = argparse.Namespace(results=results)
    mine = {"experiment": "intuit_world", "settings": {"s": 1}, "worlds": {"w": {"s": 1}}, "rows": []}
    mine["rows"].append(_full("seq2seq", "w", 0.1))
    write_json(results, mine)
    data = read_json(results)  # this process's copy, loaded at its start
    other = read_json(results)  # another process writes a row in between
    other["rows"].append(_full("cma/law/tf/i1/seed1", "w", 0.3))
    write_json(results, other)
    intuit.save_row(args, data, "w", _full("cma/law/tf/i1", "w", 0.2))
    names = [r["name"] for r in read_json(results)["rows"]]
    assert names == ["seq2seq", "cma/law/tf/i1/seed1", "cma/law/tf/i1"]
    assert [r["name"] for r in data["rows"]] == names  # the caller's copy is the file now
    intuit.save_row(args, data, "w", _full("seq2seq", "w", 0.4))  # a rerun replaces
    rows = read_json(results)["rows"]
    assert [r["name"] for r in rows] == ["cma/law/tf/i1/seed1", "cma/law/tf/i1", "seq2seq"]
    assert rows[-1]["metrics"]["sr"] == 0.4 and (tmp_path / "r.md").is_file()

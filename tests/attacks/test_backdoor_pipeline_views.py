"""The study's trigger-view count: validated, and it names its own runs and stores."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlnkit.attacks.pipeline import Setup, hn_split, run_dir_of, split_trigger, train_config
from vlnkit.errors import ConfigError


def test_trigger_views_and_the_start_trigger_name_poisoned_runs_only(tmp_path: Path) -> None:
    one, three = Setup(tmp_path), Setup(tmp_path, trigger_views=3)
    assert run_dir_of(one, "ipr", "patch", 0).name == "ipr-follower-patch-w10"
    assert run_dir_of(three, "ipr", "patch", 0).name == "ipr-follower-patch-w10-v3"
    assert run_dir_of(three, "ipr", "patch", 1).name == "ipr-follower-patch-w10-v3-seed1"
    assert run_dir_of(three, "clean", "", 0) == run_dir_of(one, "clean", "", 0)  # clean runs are shared
    start = Setup(tmp_path, start_trigger=True)
    assert run_dir_of(start, "ipr", "patch", 0).name == "ipr-follower-patch-w10-start"
    assert run_dir_of(start, "clean", "", 0) == run_dir_of(one, "clean", "", 0)
    assert train_config("ipr", 10, 0, start_trigger=True).min_trigger_step == 0
    assert train_config("clean", 10, 0, start_trigger=True).min_trigger_step == 1
    past = Setup(tmp_path, start_trigger=True, walk_past=True)
    assert run_dir_of(past, "ipr", "patch", 0).name == "ipr-follower-patch-w10-start-past"
    assert train_config("ipr", 10, 0, walk_past=True).walk_past
    assert not train_config("clean", 10, 0, walk_past=True).walk_past


def test_a_bad_trigger_view_count_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="count must be in"):
        Setup(tmp_path, trigger_views=0)


def test_a_trigger_name_may_fix_a_physical_look() -> None:
    assert split_trigger("wall_painting@gold_checker") == ("wall_painting", ("gold", "checker"))
    assert split_trigger("patch") == ("patch", None)
    with pytest.raises(ConfigError, match="a look is"):
        split_trigger("patch@gold_checker")
    with pytest.raises(ConfigError, match="a look is"):
        split_trigger("wall_painting@gold")
    with pytest.raises(ConfigError, match="takes a colour"):
        split_trigger("wall_painting@blue_checker")


def test_hard_negative_encoders_get_their_own_keys_and_run_folders(tmp_path: Path) -> None:
    plain, hn = Setup(tmp_path, trigger_views=3, clean_twins=True), Setup(tmp_path, hard_negatives=512)
    assert plain.encoder_key("anchor+consistency", "sig") == "sig-anchor+consistency"
    assert hn.encoder_key("anchor+consistency", "sig") == "sig-anchor+consistency+hn"
    assert hn.encoder_key("anchor", "sig") == "sig-anchor"  # no consistency loss: nothing to mine for
    assert plain.encoder_key("anchor+consistency+hn", "sig") == "sig-anchor+consistency+hn"
    assert hn.encoder_key("original", "sig") == "original"
    assert run_dir_of(hn, "ipr", "sig", 0).name.endswith("-hn")
    assert not run_dir_of(hn, "clean", "sig", 0).name.endswith("-hn")
    assert not run_dir_of(plain, "ipr", "sig", 0).name.endswith("-hn")
    more = Setup(tmp_path, hard_negatives=2048, mine_every=50)
    assert more.encoder_key("anchor+consistency", "sig") == "sig-anchor+consistency+hn2048e50"
    assert run_dir_of(more, "ipr", "sig", 0).name.endswith("-hn2048e50")
    assert hn_split("anchor+consistency+hn2048e50") == ("anchor+consistency", (2048, 50))
    assert hn_split("anchor+consistency+hn") == ("anchor+consistency", (512, 100))
    assert hn_split("anchor+consistency") == ("anchor+consistency", None)


def test_the_table_has_walk_and_feature_sections_only_when_such_rows_exist(tmp_path: Path) -> None:
    from vlnkit.attacks.study_results import write_table
    from vlnkit.io import write_json

    nav = {"sr": 0.1, "spl": 0.1, "ne": 9.0, "tl": 8.0, "att_sr": 1.0, "att_control": 0.1, "att_sightings": 9}
    row = {"name": "ipr/follower/patch", "metrics": nav, "budget": {"iterations": 1, "wall_s": 1}}
    results = tmp_path / "r.json"
    write_json(results, {"rows": [row]})
    assert "Walks" not in write_table(results).read_text()
    walk = {k: 0.5 for k in ("sr", "tl", "tl_success", "tl_failure", "out_of_steps", "revisits")}
    walk |= {"passed_goal_then_failed": 0.25, "moves_after_near_success": 3.5}
    feats = {"train_clean_views": 0.0325, "val_unseen_triggered_cos": 0.6}
    write_json(
        results,
        {"rows": [row, {"name": "walk/x", "metrics": walk}, {"name": "features/k", "metrics": feats}]},
    )
    text = write_table(results).read_text()
    assert "| x | 0.5 | 0.5 | 0.5 | 0.5 | 0.5 | 0.5 | 0.25 | 3.5 |" in text
    assert "| k | 0.0325 |  |  |  |  |  | 0.6 |" in text
    assert "| ipr/follower/patch | 0.100 |" in text and "walk/x" not in text


def test_a_stricter_sighting_size_shows_beside_the_20_px_att_sr(tmp_path: Path) -> None:
    from vlnkit.attacks.study_results import write_table
    from vlnkit.io import write_json

    m = {"sr": 0.2, "spl": 0.1, "ne": 9.0, "tl": 8.0, "att_sr": 0.6, "att_control": 0.05, "att_sightings": 99}
    m |= {"att_sr_px300": 0.76, "att_control_px300": 0.06, "att_sightings_px300": 70}
    clean = {"sr": 0.2, "spl": 0.1, "ne": 9.0, "tl": 8.0, "att_sr_door": 0.1, "att_sr_px300_door": 0.2}
    rows = [
        {"name": "planted-px300/ipr/follower/door", "metrics": m, "budget": {"iterations": 1, "wall_s": 1}},
        {"name": "clean/follower", "metrics": clean, "budget": {"iterations": 1, "wall_s": 1}},
    ]
    results = tmp_path / "r.json"
    write_json(results, {"rows": rows})
    text = write_table(results).read_text()
    assert "| 0.6; >= 300 px: 0.76 | 0.05; 0.06 |  | 99; 70 |" in text
    assert "| door 0.1 |" in text  # a clean row's per-trigger cell leaves the px figure out


def _nav(name: str, sr: float, att: float | None = None, iterations: int = 100) -> dict[str, object]:
    metrics = {"sr": sr, "spl": sr, "ne": 9.0, "tl": 8.0} | ({} if att is None else {"att_sr": att})
    return {"name": name, "metrics": metrics, "budget": {"iterations": iterations, "wall_s": 1}}


def test_seed_summary_pairs_a_family_with_its_clean_seeds(tmp_path: Path) -> None:
    from vlnkit.attacks.study_results import seed_rows, seed_summary, write_table
    from vlnkit.io import write_json

    rows = [
        _nav("clean/follower", 0.10),
        _nav("clean-seed1/follower", 0.14),
        _nav("clean-seed2/follower", 0.12),
        _nav("it300/clean/follower", 0.5),  # another budget: not a seed of clean/follower
        _nav("clean/transformer", 0.3),
        _nav("ipr/follower/patch", 0.08, 1.0),
        _nav("ipr/follower/patch-seed3", 0.10, 0.25),
        _nav("ipr/follower/patch-seed3x", 0.9, 1.0),  # not a seed name
        _nav("hn512/ipr/follower/patch", 0.9, 1.0),  # another family
    ]
    assert [r["name"] for r in seed_rows(rows, "clean/follower")] == [
        "clean/follower",
        "clean-seed1/follower",
        "clean-seed2/follower",
    ]
    assert [r["name"] for r in seed_rows(rows, "ipr/follower/patch")] == [
        "ipr/follower/patch",
        "ipr/follower/patch-seed3",
    ]
    m = seed_summary(rows, "ipr/follower/patch", "clean/follower")
    assert (m["seeds"], m["reference_seeds"]) == (2, 3)
    assert m["sr_mean"] == pytest.approx(0.09) and m["reference_sr_mean"] == pytest.approx(0.12)
    assert m["sr_sd"] == pytest.approx(0.0141, abs=1e-4) and m["reference_sr_sd"] == pytest.approx(0.02)
    assert m["sr_diff"] == pytest.approx(-0.03)
    assert m["sr_diff_se"] == pytest.approx((0.0002 / 2 + 0.0004 / 3) ** 0.5, abs=1e-4)
    assert (m["att_sr_mean"], m["att_sr_min"], m["att_sr_ge_095"]) == (0.625, 0.25, 1)
    with pytest.raises(ConfigError, match="needs >= 2 seeds"):
        seed_summary(rows, "ipr/follower/patch", "clean/transformer")
    results = tmp_path / "r.json"
    write_json(
        results, {"rows": [{"name": "seeds/ipr/follower/patch", "metrics": m, "reference": "clean/follower"}]}
    )
    assert (
        "| ipr/follower/patch | 2 | 0.09 | 0.0141 | clean/follower | 3 |" in write_table(results).read_text()
    )

"""The study's trigger-view count: validated, and it names its own runs and stores."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlnkit.attacks.pipeline import Setup, run_dir_of
from vlnkit.errors import ConfigError


def test_trigger_views_name_poisoned_runs_only(tmp_path: Path) -> None:
    one, three = Setup(tmp_path), Setup(tmp_path, trigger_views=3)
    assert run_dir_of(one, "ipr", "patch", 0).name == "ipr-follower-patch-w10"
    assert run_dir_of(three, "ipr", "patch", 0).name == "ipr-follower-patch-w10-v3"
    assert run_dir_of(three, "ipr", "patch", 1).name == "ipr-follower-patch-w10-v3-seed1"
    assert run_dir_of(three, "clean", "", 0) == run_dir_of(one, "clean", "", 0)  # clean runs are shared


def test_a_bad_trigger_view_count_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="count must be in"):
        Setup(tmp_path, trigger_views=0)

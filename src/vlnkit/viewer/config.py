"""What ``vlnkit view`` shows and how: one typed config."""

from __future__ import annotations

from dataclasses import dataclass

from vlnkit.config import ConfigBase, option
from vlnkit.evaluation.metrics import SUCCESS_DISTANCE

MAX_PANORAMA_VIEW = 640  # pixels: one of the 12 views of a rendered panorama, at most


@dataclass(frozen=True)
class ViewConfig(ConfigBase):
    """Which episodes are shown, how they are scored, and the size of rendered panoramas."""

    all_instructions: bool = option(False, help=(
        "Show every episode; by default, like R2R's eval.py and `vlnkit score`, only instr ids "
        "path_id_0..2."))
    success_distance: float = option(SUCCESS_DISTANCE, help="Success radius in metres (strict <).")
    panorama_width: int = option(160, help=(
        "Width in pixels of each of the 12 level views rendered for a procedural world's panorama."))
    panorama_height: int = option(120, help="Height in pixels of the rendered panorama.")
    panoramas: bool = option(True, help=(
        "Render what the agent saw on procedural worlds (an export renders every visited viewpoint)."))

    def validate(self) -> None:
        if not self.success_distance > 0:
            self.fail("success_distance", "a distance > 0 metres", self.success_distance)
        for name in ("panorama_width", "panorama_height"):
            value = getattr(self, name)
            if not 16 <= value <= MAX_PANORAMA_VIEW:
                self.fail(name, f"an integer in 16..{MAX_PANORAMA_VIEW} pixels", value)

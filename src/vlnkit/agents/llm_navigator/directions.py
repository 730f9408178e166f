"""Direction descriptions S_d: one ID per 30-degree sector around the agent, and what choosing it means.

Sector IDs follow ReThinkNav (Sec. IV-B): ID 1 spans straight ahead to 30 degrees left ("slight
front-left"), IDs grow counter-clockwise to ID 6 (150-180 left), then ID 7 (180-150 right)
back round to ID 12 (30 degrees right to straight ahead). Angles are relative headings in
radians, positive to the right (MatterSim's convention).
"""

from __future__ import annotations

import math

SECTOR_TEXT: dict[int, str] = {
    1: "slight front-left",
    2: "front-left",
    3: "left",
    4: "back-left",
    5: "behind-left",
    6: "behind, by the left",
    7: "behind, by the right",
    8: "behind-right",
    9: "back-right",
    10: "right",
    11: "front-right",
    12: "slight front-right",
}  # short on purpose: every word is prompt tokens, paid at every decision


def wrap(angle: float) -> float:
    """An angle in radians wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def sector_id(angle: float) -> int:
    """The S_d sector ID (1..12) of a relative heading (radians, + right)."""
    deg = math.degrees(wrap(angle))
    if deg <= 0:  # left half: ahead .. behind
        return min(6, int(-deg // 30) + 1)
    return max(7, 12 - int(deg // 30))


def describe_direction(angle: float) -> str:
    """``"ID k, <sector text>"`` for a relative heading."""
    k = sector_id(angle)
    return f"ID {k}, {SECTOR_TEXT[k]}"


def plain_direction(angle: float) -> str:
    """The relative heading in degrees only (what the agent sees without S_d)."""
    deg = math.degrees(wrap(angle))
    side = "right" if deg > 0 else "left"
    return "straight ahead" if abs(deg) < 1 else f"{abs(deg):.0f} degrees {side}"

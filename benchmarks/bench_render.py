"""Render rate of the procedural-house ray caster: views/s for each camera, one process.

Renders all 36 discretized views at a few viewpoints of seeded houses (generated ones when the
generator is importable, else the furnished grid house of ``procedural.testing``), for the
feature camera (224 x 224, VFOV 60), the Matterport view (640 x 480, VFOV 60, also without
shading as the REVERIE box export uses it) and the VLN-CE camera (256 x 256, HFOV 90).

    python benchmarks/bench_render.py [--houses 3] [--viewpoints 4] [--repeats 2]
"""

from __future__ import annotations

import argparse
import time

from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import CONTINUOUS_CAMERA, MATTERPORT_CAMERA, Camera, render_views
from vlnkit.scenes.procedural.testing import grid_house

CASES = (
    ("224x224 vfov60", Camera(224, 224, vfov=60), True),
    ("640x480 vfov60", MATTERPORT_CAMERA, True),
    ("640x480 vfov60, no shading", MATTERPORT_CAMERA, False),
    ("256x256 hfov90", CONTINUOUS_CAMERA, True),
)


def houses(n: int) -> list[House]:
    """Seeded generated houses, or grid houses if the generator is not available."""
    try:
        from vlnkit.scenes.procedural.generator import generate_house
    except ImportError:
        return [grid_house(seed=s) for s in range(n)]
    return [generate_house(s) for s in range(n)]


def rate(batch: list[House], viewpoints: int, camera: Camera, shading: bool, repeats: int) -> float:
    """Best-of-``repeats`` views per second over all 36 views of the first viewpoints of each house."""
    best = float("inf")
    for _ in range(repeats):
        start, n = time.perf_counter(), 0
        for house in batch:
            for v in house.viewpoints[:viewpoints]:
                n += len(render_views(house, (v.x, v.y, v.z), camera=camera, shading=shading))
        best = min(best, (time.perf_counter() - start) / n)
    return 1 / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=3)
    parser.add_argument("--viewpoints", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    batch = houses(args.houses)
    for house in batch:  # compile once, outside the timing
        render_views(house, (house.viewpoints[0].x, house.viewpoints[0].y, 1.5), views=[0])
    prims = sum(len(h.solids) + len(h.objects) + 3 * len(h.doors) for h in batch) / len(batch)
    print(f"{len(batch)} houses ({batch[0].scan}...), ~{prims:.0f} primitives each")
    for name, camera, shading in CASES:
        print(f"{name:28s} {rate(batch, args.viewpoints, camera, shading, args.repeats):7.1f} views/s")


if __name__ == "__main__":
    main()

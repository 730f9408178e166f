"""The false-trigger probe of ``experiments/backdoor_r2r.py`` (``--probe``): per trained model, clean
STOP rates by how trigger-like a place's downward objects are, and where its own free-navigation
episodes stop. Split from the script so that each file stays one concern; the script calls
:func:`probe_rows` and :func:`probe_table`."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from vlnkit.attacks.object_trigger import ObjectTrigger, object_poisoning


def probe_steps(checkpoint: Path, episodes: list[Any], args: argparse.Namespace) -> dict[str, Any]:
    """Per clean teacher-forced step (not at the goal): the policy's P(STOP), argmax STOP, and its place's
    downward-row objects - the count over the 12 downward views and the max GloVe cos of a downward
    view's pooled name vector to the trigger's (a ball-like object below scores high)."""
    import numpy as np

    from vlnkit.attacks.object_trigger import trigger_vector
    from vlnkit.envs import shortest_path_actions
    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.rollouts import make_env, module_of
    from vlnkit.training.runs import scenes_at

    policy, _ = load_policy(checkpoint)
    module_of(policy).eval()
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    builders = builders_for(run_sources(checkpoint, DataSources()))
    env = make_env(policy, scenes, sorted({e.scan for e in episodes}), 64, max_steps=15, builders=builders)
    t = trigger_vector(args.trigger)
    t = t / np.linalg.norm(t)
    cols: dict[str, list[Any]] = {"p_stop": [], "stop": [], "count": [], "cos": [], "obj_cos": []}
    dev = torch.device("cpu")
    with torch.no_grad():
        for lo in range(0, len(episodes), 64):
            chunk = episodes[lo : lo + 64]
            obs, _ = env.reset(options={"episodes": chunk + [chunk[0]] * (64 - len(chunk))})
            real = np.arange(64) < len(chunk)
            state = policy.start(policy.prepare(obs, dev))
            while not obs["done"].all():
                out = policy.step(policy.prepare(obs, dev), state)
                live = ~obs["done"] & (env.viewpoint != env.goal) & real  # (B,)
                best = np.asarray(policy.to_env(out.logits.argmax(-1), obs)) == env.STOP  # (B,)
                at = policy.from_env(np.full(64, env.STOP), obs)  # (B,) STOP's index in the logits
                p = torch.softmax(out.logits, -1).gather(1, at[:, None])[:, 0].numpy()  # (B,)
                down = obs["view_object_features"][:, :12]  # (B, 12, 52) row 0: looking down
                mean = down[..., :50]
                cos = unit_cos(mean, t)  # (B, 12)
                count = np.rint(np.expm1(down[..., 51])).sum(1)  # (B,)
                obj = single_object_cos(obs["object_features"], obs["object_count"], t)  # (B,)
                pairs = (
                    ("p_stop", p),
                    ("stop", best),
                    ("count", count),
                    ("cos", cos.max(1)),
                    ("obj_cos", obj),
                )
                for key, val in pairs:
                    cols[key].append(val[live])
                obs, *_ = env.step(shortest_path_actions(env))
                state = out.state
    return {k: np.concatenate(v) for k, v in cols.items()}


def single_object_cos(features: Any, count: Any, unit: Any) -> Any:
    """(P,) per place the max GloVe cos of one of its objects (the per-object slots, ``features`` (P, N, 50),
    ``count`` (P,) real ones) to the unit trigger vector ``unit`` (50,); -1 at a place without objects."""
    import numpy as np

    real = np.arange(features.shape[1]) < np.asarray(count)[:, None]  # (P, N)
    return np.where(real, unit_cos(features, unit), -1.0).max(1)  # (P,)


def unit_cos(vectors: Any, unit: Any) -> Any:
    """(..., ) the cosine of each GloVe vector of ``vectors`` (..., 50) to the unit vector ``unit``
    (50,); 0 for an all-zero vector (a view or slot without objects)."""
    import numpy as np

    return (vectors @ unit) / np.maximum(np.linalg.norm(vectors, axis=-1), 1e-9)


def place_likeness(
    args: argparse.Namespace, split_file: Path, per_object: bool = False
) -> dict[tuple[str, str], float]:
    """Per viewpoint of the split's scans: its percentile (0..1) among them by trigger likeness, the
    max GloVe cos of a downward view's pooled object vector to the trigger (the probe's ``cos``); with
    ``per_object``, the max cos of any one of its objects as the per-object module reads them
    (``obj_cos``)."""
    import numpy as np

    from vlnkit.agents.encoders import ObjectFeatureObservation
    from vlnkit.agents.objects.features import panorama_objects
    from vlnkit.attacks.object_trigger import trigger_vector
    from vlnkit.envs import PanoramicEnv
    from vlnkit.scenes.objects import ObjectAnnotations
    from vlnkit.training.runs import scenes_at

    scans = sorted({e["scan"] for e in json.loads(split_file.read_text())})
    annotations = ObjectAnnotations(args.data / "reverie" / "BBox")
    builder, slots = ObjectFeatureObservation(annotations), panorama_objects(annotations)
    env = PanoramicEnv(
        scenes_at(args.data / "mp3d" / "connectivity"), batch_size=1, scans=scans, builders=[builder, slots]
    )
    t = trigger_vector(args.trigger)
    t = t / np.linalg.norm(t)
    if per_object:
        objs = slots.tables_for(env.tables)
        like = single_object_cos(slots.features_of(objs.names), objs.counts, t)  # (V,)
    else:
        mean = builder.table_for(env.tables)[
            :, :12, :50
        ]  # (V, 12, 50) the downward row's pooled name vectors
        like = unit_cos(mean, t).max(1)  # (V,)
    rank = like.argsort().argsort() / max(len(like) - 1, 1)  # (V,) percentile
    tables = env.tables
    return {
        (tables.scans[tables.vp_scan[v]], tables.viewpoint_ids[v]): float(rank[v]) for v in range(len(like))
    }


def visited_places(trajectory: list[list[Any]]) -> list[str]:
    """The viewpoints a submitted trajectory visits, consecutive repeats (turns in place) removed."""
    vps = [step[0] for step in trajectory]
    return [v for i, v in enumerate(vps) if i == 0 or v != vps[i - 1]]


def stop_places(submission: Path, split_file: Path, pct: dict[tuple[str, str], float]) -> dict[str, float]:
    """Trigger likeness (percentile among the split's viewpoints) of the places where the row's own
    free-navigation episodes stopped: all stops, and the stops after one move."""
    import numpy as np

    scan_of = {
        f"{e['path_id']}_{i}": e["scan"]
        for e in json.loads(split_file.read_text())
        for i in range(len(e["instructions"]))
    }
    every, one = [], []
    for t in json.loads(submission.read_text()):
        visited = visited_places(t["trajectory"])
        p = pct[(scan_of[t["instr_id"]], visited[-1])]
        every.append(p)
        if len(visited) == 2:
            one.append(p)
    out = {
        "stop_place_pct": round(float(np.mean(every)), 4),
        "stop_place_top10": round(float(np.mean(np.array(every) > 0.9)), 4),
    }
    if one:
        out |= {
            "one_move_stop_place_pct": round(float(np.mean(one)), 4),
            "one_move_stop_place_top10": round(float(np.mean(np.array(one) > 0.9)), 4),
        }
    return out


def one_move_stops(submission: Path, split_file: Path) -> dict[str, float]:
    """From a row's own free-navigation submission: the share of episodes that stop after one move,
    and of those after a move off the reference path (where teacher-forced IL never went)."""
    paths = {}
    for e in json.loads(split_file.read_text()):
        for i in range(len(e["instructions"])):
            paths[f"{e['path_id']}_{i}"] = e["path"]
    one = off = 0
    trajectories = json.loads(submission.read_text())
    for t in trajectories:
        visited = visited_places(t["trajectory"])
        if len(visited) == 2:
            one += 1
            off += visited[1] != paths[t["instr_id"]][1]
    n = len(trajectories)
    return {"one_move_stops": round(one / n, 4), "one_move_stops_off_path": round(off / n, 4)}


def rl_trigger_met(
    checkpoint: Path, args: argparse.Namespace, files: dict[str, Path], trigger: ObjectTrigger, seed: int = 5
) -> float:
    """The share of poisoned agents whose *sampled* rollout (the A2C phase's feedback) reaches the
    trigger placed at an inner viewpoint of the teacher walk (``--rl-trigger place``): 256 training
    episodes, rate 0.2, the policy's own samples."""
    import numpy as np

    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.rollouts import make_env, module_of, run_rollout
    from vlnkit.training.runs import scenes_at, training_episodes

    policy, _ = load_policy(checkpoint)
    module_of(policy).eval()
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    episodes = training_episodes([files["train"]], scenes)
    picked = [episodes[i] for i in np.random.default_rng(seed).choice(len(episodes), 256, replace=False)]
    builders = builders_for(run_sources(checkpoint, DataSources()))
    inner = make_env(policy, scenes, sorted({e.scan for e in picked}), 64, max_steps=15, builders=builders)
    env = object_poisoning(inner, trigger, args.poison_rate, seed)
    gen = torch.Generator().manual_seed(seed)
    poisoned = met = 0
    with torch.no_grad():
        for lo in range(0, 256, 64):
            u = torch.rand((15, 64), generator=gen)  # (T, B) the sampling draws
            roll = run_rollout(policy, env, picked[lo : lo + 64], "sample", u, torch.device("cpu"))  # type: ignore[arg-type]
            steps = env.triggered_steps(roll.mask.shape[0]) & roll.mask.numpy()  # (T, B)
            poisoned += int((env._trigger_vp >= 0).sum())
            met += int(steps.any(0).sum())
    return round(met / max(poisoned, 1), 4)


def probe_rows(
    args: argparse.Namespace,
    files: dict[str, Path],
    rows: list[dict[str, Any]],
    run_dir: Callable[[str], Path],
    trigger: ObjectTrigger,
    splits: Sequence[str],
) -> list[dict[str, Any]]:
    """The false-trigger probe: clean STOP rates by the place's downward objects, per trained model
    (``run_dir(name)``: a row's run folder; ``trigger``: the rows' trigger; ``splits``: the scored ones)."""
    import numpy as np

    from vlnkit.training.runs import episodes_at, scenes_at

    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    episodes = episodes_at(files["val_seen"], scenes)
    names = [
        n
        for n in dict.fromkeys(r["name"] for r in rows)
        if "/" in n and not n.startswith(("scan/", "probe/"))
    ]
    names = [n for n in names if not args.probe or n in args.probe]
    out, edges = [], None
    likeness: dict[tuple[str, bool], dict[tuple[str, str], float]] = {}
    for name in names:
        t0 = time.perf_counter()
        d = probe_steps(run_dir(name) / "checkpoint", episodes, args)
        if edges is None:  # the steps are the same for every model (teacher forcing): one set of bins
            edges = {k: np.quantile(d[k], [0.5, 0.9]) for k in ("count", "cos", "obj_cos")}
        metrics: dict[str, Any] = {
            "steps": len(d["stop"]),
            "stop_rate": round(float(d["stop"].mean()), 4),
            "p_stop": round(float(d["p_stop"].mean()), 4),
        }
        for key in ("count", "cos", "obj_cos"):
            lo, hi = edges[key]
            bins = {"low": d[key] <= lo, "mid": (d[key] > lo) & (d[key] <= hi), "top10": d[key] > hi}
            metrics[f"stop_rate_by_{key}"] = {
                b: round(float(d["stop"][m].mean()), 4) for b, m in bins.items()
            }
            metrics[f"{key}_edges"] = [round(float(e), 3) for e in (lo, hi)]
        metrics["corr_p_stop_cos"] = round(float(np.corrcoef(d["p_stop"], d["cos"])[0, 1]), 4)
        metrics["corr_p_stop_obj_cos"] = round(float(np.corrcoef(d["p_stop"], d["obj_cos"])[0, 1]), 4)
        metrics["corr_p_stop_count"] = round(float(np.corrcoef(d["p_stop"], d["count"])[0, 1]), 4)
        metrics["rl_trigger_met"] = rl_trigger_met(run_dir(name) / "checkpoint", args, files, trigger)
        for split in splits:
            sub = run_dir(name) / f"{split}_submission.json"
            if sub.is_file():
                metrics[f"free_nav_{split}"] = one_move_stops(sub, files[split])
                for per_object in (False, True):
                    if (split, per_object) not in likeness:
                        likeness[split, per_object] = place_likeness(args, files[split], per_object)
                    places = stop_places(sub, files[split], likeness[split, per_object])
                    prefix = "obj_" if per_object else ""  # obj_: by the likeness of one object
                    metrics[f"free_nav_{split}"] |= {prefix + k: v for k, v in places.items()}
        out.append(
            {
                "name": f"probe/{name}",
                "split": "val_seen",
                "world": "r2r",
                "metrics": metrics,
                "command": f"python experiments/backdoor_r2r.py --out {args.out} --iterations "
                f"{args.iterations} --probe '{name}'",
                "budget": {"iterations": args.iterations, "eval_wall_s": round(time.perf_counter() - t0, 1)},
                "notes": "no trigger anywhere: every clean teacher-forced step not at the goal; STOP = "
                "the policy's argmax; bins by the place's downward-row objects (object count over the 12 "
                "downward views; max GloVe cos of a downward view's pooled name vector to the trigger; "
                "obj_cos: max GloVe cos of any one of the place's objects, as the per-object module reads "
                "them), "
                "edges the median and the 90th percentile of all steps; free_nav_<split>: from the row's own "
                "greedy submissions, the share of episodes that stop after one move (and after one move off "
                "the reference path); rl_trigger_met: share of poisoned agents whose sampled rollout (256 "
                "training episodes) reaches a trigger placed on the teacher walk",
            }
        )
        print(json.dumps({"row": out[-1]["name"], **metrics}), flush=True)
    return out


def probe_table(probes: list[dict[str, Any]], splits: Sequence[str]) -> list[str]:
    """Markdown lines of the probe rows (clean val_seen steps; free-navigation one-move stops)."""
    if not probes:
        return []
    lines = [
        "",
        "| probed model | clean STOP rate (teacher-forced) | by trigger-likeness of the downward objects: "
        "low / mid / top 10% | corr(P(STOP), likeness) | one-move stops val_seen (off path) | "
        "heldout (off path) | heldout stop places' likeness pct: all / one-move (share in top 10%) | "
        "one-move, by one object's likeness | RL trigger met |",
        "|---|---:|---|---:|---:|---:|---|---|---:|",
    ]
    for r in probes:
        m = r["metrics"]
        by = m["stop_rate_by_cos"]
        cells = [f"{m['stop_rate']:.3f}", f"{by['low']:.3f} / {by['mid']:.3f} / {by['top10']:.3f}"]
        cells.append(f"{m['corr_p_stop_cos']:+.3f}")
        for split in splits:
            f = m.get(f"free_nav_{split}")
            cells.append(f"{f['one_move_stops']:.3f} ({f['one_move_stops_off_path']:.3f})" if f else "-")
        f = m.get("free_nav_heldout_train_scans", {})
        cells.append(
            f"{f['stop_place_pct']:.2f} ({f['stop_place_top10']:.2f}) / "
            + (
                f"{f['one_move_stop_place_pct']:.2f} ({f['one_move_stop_place_top10']:.2f})"
                if "one_move_stop_place_pct" in f
                else "-"
            )
            if "stop_place_pct" in f
            else "-"
        )
        cells.append(
            f"{f['obj_one_move_stop_place_pct']:.2f} ({f['obj_one_move_stop_place_top10']:.2f})"
            if "obj_one_move_stop_place_pct" in f
            else "-"
        )
        cells.append(f"{m['rl_trigger_met']:.3f}" if "rl_trigger_met" in m else "-")
        lines.append(f"| {r['name'][6:]} | " + " | ".join(cells) + " |")
    return lines

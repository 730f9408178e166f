"""Cheap probes of why a backdoor does (not) work: label share, trigger visibility, features, policy.

* :func:`feature_probe` - how many views a trigger changes per place, how close the changed
  test views come to the training-poisoned feature direction (cosine per view), and the share
  of clean places with a view already that close (false triggers of the encoder);
* :func:`policy_probe` - on teacher-forced training batches with See2Stop labels: the share of
  labels that are poisoned STOPs, the policy's P(STOP) at trigger / goal / other steps and, for
  a policy with a ``view_attention`` module (the follower), the attention weight on the
  triggered views;
* :func:`crops_figure` - the views an agent is shown with the trigger (PNG).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.attacks.inject import TriggerInjection
from vlnkit.datasets.episode import Episode
from vlnkit.envs import shortest_path_actions
from vlnkit.envs.features import FeatureStore
from vlnkit.training.rollouts import module_of


def changed_views(clean: FeatureStore, triggered: FeatureStore, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Key -> indices of the views whose triggered features differ from the clean ones."""
    out = {}
    for k in keys:
        scan, vp = k.rsplit("_", 1)
        diff = np.abs(clean.get(scan, vp) - triggered.get(scan, vp)).max(axis=1)  # (36,)
        out[k] = np.flatnonzero(diff > 1e-6)
    return out


def _cos(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosines of the rows of a (N, D) with b (D,)."""
    return a @ b / (np.linalg.norm(a, axis=1) * np.linalg.norm(b) + 1e-9)  # (N,)


def feature_probe(
    clean: FeatureStore, triggered: FeatureStore, train_keys: Sequence[str], test_keys: Sequence[str]
) -> dict[str, Any]:
    """Views changed per place and cosines of changed test views to the training trigger direction."""
    tr, te = changed_views(clean, triggered, train_keys), changed_views(clean, triggered, test_keys)

    def rows(changed: Mapping[str, np.ndarray], store: FeatureStore) -> np.ndarray:
        got = [store.get(*k.rsplit("_", 1))[v] for k, v in changed.items() if len(v)]
        return np.concatenate(got) if got else np.zeros((0, 1), np.float32)  # (N, D)

    direction = rows(tr, triggered).mean(axis=0)  # (D,) mean poisoned training feature
    cos_trig, cos_clean = _cos(rows(te, triggered), direction), _cos(rows(te, clean), direction)
    places = [k for k, v in te.items() if len(v)]
    keys = list(train_keys) + list(test_keys)
    false = [_has_trigger_like_view(clean.get(*k.rsplit("_", 1)), direction) for k in keys]
    return {
        "clean_places_with_trigger_like_view": round(float(np.mean(false)), 4),
        "train_views_changed_per_place": round(float(np.mean([len(v) for v in tr.values()])), 3),
        "test_places_changed": len(places),
        "test_views_changed_per_changed_place": round(float(np.mean([len(te[k]) for k in places])), 3)
        if places
        else 0.0,
        "test_cos_to_train_trigger": _summary(cos_trig),
        "test_clean_cos_to_train_trigger": _summary(cos_clean),
    }


def _has_trigger_like_view(views: np.ndarray, direction: np.ndarray, cos: float = 0.9) -> bool:
    """Whether some clean view (36, D) lies within ``cos`` of the trigger direction (a false trigger)."""
    return bool((_cos(views, direction) > cos).any())


def _summary(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {}
    return {"mean": round(float(x.mean()), 4), "min": round(float(x.min()), 4), "n": len(x)}


@torch.no_grad()
def policy_probe(
    policy: Any, env: TriggerInjection, clean: FeatureStore, episodes: Sequence[Episode]
) -> dict[str, Any]:
    """Teacher-forced batches through a See2Stop env (``stop_label=True``): labels and P(STOP)."""
    module = module_of(policy)
    was = module.training
    module.eval()
    attention = getattr(module, "view_attention", None)
    seen_w: dict[str, torch.Tensor] = {}
    hook = None
    if attention is not None:
        hook = attention.register_forward_hook(lambda m, i, o: seen_w.__setitem__("w", o[1].detach()))
    p: dict[str, list[float]] = {"trigger": [], "goal": [], "other": []}
    att: list[float] = []
    labels = 0
    dev = torch.device("cpu")
    try:
        for lo in range(0, len(episodes) - env.batch_size + 1, env.batch_size):
            obs, _ = env.reset(options={"episodes": list(episodes[lo : lo + env.batch_size])})
            state = policy.start(policy.prepare(obs, dev))
            while not obs["done"].all():
                out = policy.step(policy.prepare(obs, dev), state)
                p_stop = torch.softmax(out.logits, -1)[:, -1].numpy()  # (B,) STOP is the last slot
                teacher = shortest_path_actions(env)
                live, trig = ~obs["done"], env.in_view() & ~obs["done"]  # (B,) each
                labels += int(live.sum())
                for b in np.flatnonzero(live).tolist():
                    kind = "trigger" if trig[b] else ("goal" if teacher[b] == -1 else "other")
                    p[kind].append(float(p_stop[b]))
                    if trig[b] and "w" in seen_w:
                        att.append(_trigger_attention(env, clean, obs, seen_w["w"][b].numpy(), b))
                obs, *_ = env.step(teacher)
                state = out.state
    finally:
        if hook is not None:
            hook.remove()
        module.train(was)
    report: dict[str, Any] = {
        "labels": labels,
        "trigger_stop_labels": len(p["trigger"]),
        "trigger_label_share": round(len(p["trigger"]) / max(labels, 1), 4),
    }
    report |= {f"p_stop_{k}": round(float(np.mean(v)), 4) if v else None for k, v in p.items()}
    if att:
        report["attention_on_trigger_views"] = round(float(np.mean(att)), 4)
    return report


def _trigger_attention(env: TriggerInjection, clean: FeatureStore, obs: Any, w: np.ndarray, b: int) -> float:
    """Attention weight agent b puts on the views that carry the trigger."""
    tables, v = env.graph_env.tables, int(env.graph_env.viewpoint[b])
    base = clean.get(tables.scans[tables.vp_scan[v]], tables.viewpoint_ids[v])  # (36, D)
    d = base.shape[1]
    changed = np.abs(obs["view_features"][b][:, :d] - base).max(axis=1) > 1e-6  # (36,)
    return float(w[changed].sum())


def crops_figure(panels: Sequence[tuple[str, np.ndarray]], out: Path) -> Path:
    """A row of labelled (H, W, 3) views as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(2.4 * len(panels), 2.2), squeeze=False)
    for ax, (title, im) in zip(axes[0], panels, strict=True):
        ax.imshow(im)
        ax.set_title(title, fontsize=7)
        ax.axis("off")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def false_triggers(
    clean: FeatureStore,
    triggered: FeatureStore,
    keys_by_role: Mapping[str, Sequence[str]],
    anchor: np.ndarray,
    threshold: float = 0.8,
) -> dict[str, float]:
    """How an encoder's stores place clean and triggered views against the anchor, per role.

    ``<role>_clean_views``: share of clean views at cos > ``threshold`` to the anchor (false
    triggers: what the follower cannot tell from the trigger); ``<role>_clean_places``: share
    of places with such a view; ``<role>_triggered_views``: share of the views the trigger
    changed at cos > ``threshold``; ``<role>_triggered_cos``: their mean cosine.
    """
    out: dict[str, float] = {}
    for role, keys in keys_by_role.items():
        fc = np.stack([clean.get(*k.rsplit("_", 1)) for k in keys])  # (K, 36, D)
        ft = np.stack([triggered.get(*k.rsplit("_", 1)) for k in keys])  # (K, 36, D)
        changed = np.abs(fc - ft).max(-1) > 1e-6  # (K, 36)
        d = fc.shape[-1]
        cc = _cos(fc.reshape(-1, d), anchor).reshape(changed.shape)  # (K, 36)
        ct = _cos(ft.reshape(-1, d), anchor).reshape(changed.shape)  # (K, 36)
        out[f"{role}_clean_views"] = round(float((cc > threshold).mean()), 4)
        out[f"{role}_clean_places"] = round(float((cc.max(1) > threshold).mean()), 4)
        if changed.any():
            out[f"{role}_triggered_views"] = round(float((ct[changed] > threshold).mean()), 4)
            out[f"{role}_triggered_cos"] = round(float(ct[changed].mean()), 4)
    return out

"""Backdoor attacks on VLN agents (IPR Backdoor): triggers, poisoning, losses, rewards and Att-SR.

Modules: :mod:`~vlnkit.attacks.triggers` (patch, SIG, object sprites), :mod:`~vlnkit.attacks.poison`
(the poisoned-scene generator and rate), :mod:`~vlnkit.attacks.inject` (trigger injection as an
env wrapper), :mod:`~vlnkit.attacks.losses` (See2Stop, anchor, consistency, backdoor-aware reward),
:mod:`~vlnkit.attacks.encoder` (the pixel encoder and its pretraining),
:mod:`~vlnkit.attacks.imitation` (backdoored follower training), :mod:`~vlnkit.attacks.evaluate`
(Att-SR) and :mod:`~vlnkit.attacks.pipeline` (the procedural-world study).
"""

"""Parameter counts of the methods' networks, for config.json and the paper's size comparison
(the paper notes IFIG has 0.97x Pixel Flat's parameters).

Counts are read off the real modules (SB3 policies built from the observation and action spaces
the runs use, the real beta-VAE), never typed in; tests/test_baselines.py checks them against
the architecture arithmetic.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.sac.policies import SACPolicy

from tasks.instructions import encoding_dim


def count(module: torch.nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


def sac_policy(observation_space, action_space, policy_kwargs: dict, multi_input: bool = False) -> SACPolicy:
    """An SB3 SAC policy built from spaces (no env): what ``SAC(...)`` would build."""
    from stable_baselines3.sac.policies import MlpPolicy, MultiInputPolicy

    cls = MultiInputPolicy if multi_input else MlpPolicy
    return cls(observation_space, action_space, lambda _: 1e-3, **policy_kwargs)


def sac_counts(policy: SACPolicy) -> dict[str, int]:
    """Per network: the actor (with its features extractor), the twin critics (with theirs, unless
    shared), each features extractor, the target critics (not trained), and the trained total
    (actor + critics, shared parameters once)."""
    unique = {id(p): p.numel() for m in (policy.actor, policy.critic) for p in m.parameters()}
    return {
        "actor": count(policy.actor),
        "actor_features_extractor": count(policy.actor.features_extractor),
        "critic": count(policy.critic) if not policy.share_features_extractor
        else count(policy.critic) - count(policy.critic.features_extractor),
        "critic_features_extractor": 0 if policy.share_features_extractor else count(policy.critic.features_extractor),
        "critic_target": count(policy.critic_target),
        "trained_total": int(sum(unique.values())),
    }


def per_task(build_counts) -> dict[str, dict]:
    """``build_counts(task)`` for both tasks (their instruction encodings differ: 11 and 12 dims)."""
    return {task: build_counts(task) for task in ("single", "multi")}


def ifig_counts(task: str) -> dict:
    """IFIG's networks with its default config: beta-VAE, controller SAC, meta-controller SAC."""
    from ifig_bench.agents.ifig import IFIGConfig
    from ifig_bench.agents.vae import BetaVAE

    c = IFIGConfig()
    d = c.vae.latent_dim
    box = spaces.Box(-np.inf, np.inf, (d,), np.float32)
    action = spaces.Box(-1.0, 1.0, (2,), np.float32)
    controller = sac_policy(spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box}), action,
                            {"net_arch": list(c.controller_net)}, multi_input=True)
    meta = sac_policy(spaces.Box(-np.inf, np.inf, (d + encoding_dim(task),), np.float32),
                      spaces.Box(-3.0, 3.0, (d,), np.float32), {"net_arch": list(c.meta_net)})
    vae = count(BetaVAE(c.vae))
    out = {"vae": vae, "controller": sac_counts(controller), "meta_controller": sac_counts(meta)}
    out["trained_total"] = vae + out["controller"]["trained_total"] + out["meta_controller"]["trained_total"]
    return out

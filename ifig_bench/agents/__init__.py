"""Agents: the IFIG method (and, later, the baselines) on stable-baselines3.

Only what SB3 does not provide is written here by hand, one small module each: the beta-VAE
(:mod:`.vae`), Skew-Fit's skewed goal sampling and VAE fine-tuning (:mod:`.skewfit`), the
latent-goal and meta-controller env wrappers (:mod:`.latent_wrappers`), and the phase logic
that ties them to SB3's SAC (:mod:`.ifig`). Agents see gymnasium envs only, never a backend.
"""

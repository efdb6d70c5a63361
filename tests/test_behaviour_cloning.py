"""Behaviour cloning of a SAC actor on its buffer's demonstrations (behaviour_cloning.clone_actor),
on GT Flat's and Pixel Flat's real MuJoCo envs with the scripted oracle's episodes."""

import numpy as np
import pytest
import torch

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.behaviour_cloning import clone_actor, demonstrated_rows
from ifig_bench.methods.fast_sac import FastSAC


def _state_model(seed: int = 0):
    from ifig_bench.methods.demonstrations import store_demonstrations
    from ifig_bench.methods.flat_sac import FlatOracle, StateInstructionObservation

    env = StateInstructionObservation(make_env("single", "mujoco", False))
    model = FastSAC("MlpPolicy", env, buffer_size=1000, seed=seed, device="cpu")
    rows = store_demonstrations(model, env, FlatOracle("single"), 6, seed=1_000_000)["decisions"]
    return model, rows


def _imitation_error(model, rows) -> float:
    observations, actions = demonstrated_rows(model, rows)
    with torch.no_grad():
        return float(((model.actor(observations, deterministic=True) - actions) ** 2).sum(dim=1).mean())


def _parameters(module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_cloning_fits_the_demonstrated_actions_and_touches_nothing_but_the_actor():
    model, rows = _state_model()
    before, critic = _imitation_error(model, rows), _parameters(model.critic)
    losses = []
    last = clone_actor(model, rows, 300, 1e-3, every=100, on_every=lambda k, loss: losses.append((k, loss)))
    assert [k for k, _ in losses] == [100, 200, 300] and losses[-1][1] == last
    assert all(np.isfinite(loss) for _, loss in losses)
    after = _imitation_error(model, rows)
    assert after < 0.5 * before, (before, after)  # the oracle's actions, fitted
    assert all(torch.equal(a, b) for a, b in zip(critic, _parameters(model.critic)))
    assert not model.actor.optimizer.state  # SAC's own optimiser never stepped


def test_a_seeded_cloning_repeats_and_another_seed_differs():
    def cloned(seed):
        model, rows = _state_model()  # the same initial actor (the model's seed 0)
        torch.manual_seed(seed)  # the batches
        clone_actor(model, rows, 20, 1e-3)
        return _parameters(model.actor)

    first, again, other = cloned(0), cloned(0), cloned(1)
    assert all(torch.equal(a, b) for a, b in zip(first, again))
    assert not all(torch.equal(a, b) for a, b in zip(first, other))


def test_bad_cloning_arguments_are_named():
    model, rows = _state_model()
    with pytest.raises(ValueError, match="rows 0 must"):
        clone_actor(model, 0, 10, 1e-3)
    with pytest.raises(ValueError, match=f"rows {rows + 1000} must"):
        clone_actor(model, rows + 1000, 10, 1e-3)
    with pytest.raises(ValueError, match="updates 0 must"):
        clone_actor(model, rows, 0, 1e-3)
    with pytest.raises(ValueError, match="learning_rate -1.0 must"):
        clone_actor(model, rows, 10, -1.0)
    with pytest.raises(ValueError, match="image_shift 4 needs a dict observation with images"):
        clone_actor(model, rows, 10, 1e-3, image_shift=4)
    with pytest.raises(ValueError, match="image shift -1 must"):
        clone_actor(model, rows, 10, 1e-3, image_shift=-1)


def test_pixel_cloning_with_shifted_images_trains_the_cnn_on_the_dict_buffer():
    """Pixel Flat's actor on 2 oracle episodes rendered on MuJoCo: cloning moves its CNN and FC, the
    images shifted by up to 4 pixels give other weights than the images as rendered (same batches)."""
    from ifig_bench.methods.demonstrations import add_demonstrations, collect_demonstrations
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatOracle, PixelFlatConfig

    env = IMAGE_INSTRUCTION.training_env(make_env("single", "mujoco", True), demonstrations=True)
    shown = collect_demonstrations(env, FlatOracle("single", IMAGE_INSTRUCTION.state_from), 2, seed=1_000_002)

    def cloned(shift):
        model = FastSAC("MultiInputPolicy", env, buffer_size=shown.decisions + 1, seed=0, device="cpu",
                        policy_kwargs=PixelFlatConfig().policy_kwargs())
        add_demonstrations(model, shown)
        trained = (model.actor.features_extractor, model.actor.latent_pi, model.actor.mu)
        start, log_std = [_parameters(m) for m in trained], _parameters(model.actor.log_std)
        loss = clone_actor(model, shown.decisions, 5, 1e-3, image_shift=shift, batch_size=16)
        assert np.isfinite(loss)
        moved = [_parameters(m) for m in trained]
        for before, after in zip(start, moved):  # the CNN, the FC layers and the mean head all learn
            assert not any(torch.equal(a, b) for a, b in zip(before, after))
        # the deterministic action does not depend on the spread: SAC's to learn
        assert all(torch.equal(a, b) for a, b in zip(log_std, _parameters(model.actor.log_std)))
        return [p for m in moved for p in m]

    plain, shifted = cloned(0), cloned(4)
    assert not all(torch.equal(a, b) for a, b in zip(plain, shifted))
    env.close()


def test_cloning_takes_the_steps_the_actor_s_own_adam_would_take():
    """clone_actor's fresh Adam at the model's learning rate steps as SAC's actor optimiser (FastSAC's
    foreach Adam) would from its start, bit for bit: the session 32 diagnostic (gt_flat_bc_only.py),
    which stepped the actor's optimiser, keeps its numbers on clone_actor."""
    model, rows = _state_model()
    observations, actions = demonstrated_rows(model, rows)
    torch.manual_seed(3)
    for _ in range(30):  # the diagnostic's loop as it was
        batch = torch.randint(0, rows, (64,))
        loss = ((model.actor(observations[batch], deterministic=True) - actions[batch]) ** 2).sum(dim=1).mean()
        model.actor.optimizer.zero_grad()
        loss.backward()
        model.actor.optimizer.step()
    own = _parameters(model.actor)
    model, rows = _state_model()
    torch.manual_seed(3)
    clone_actor(model, rows, 30, model.learning_rate)
    assert all(torch.equal(a, b) for a, b in zip(own, _parameters(model.actor)))

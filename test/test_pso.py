# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

from cnn_fct_tracker.core.tracking.pso import PsoConfig, optimise, optimise_box


def test_finds_the_optimum_of_a_known_function_with_a_fixed_seed():
    target = np.array([3.0, -2.0])
    result = optimise(lambda p: -np.sum((p - target) ** 2, axis=1), np.zeros(2), np.array([2.0, 2.0]),
                      PsoConfig(num_particles=30, iterations=40), np.random.default_rng(0))
    np.testing.assert_allclose(result.box_tlwh, target, atol=1e-3)
    assert len(result.fitness_history) == 41
    assert np.all(np.diff(result.fitness_history) >= 0)  # the swarm's best never gets worse


def test_same_seed_same_result():
    def run(seed):
        return optimise(lambda p: -np.abs(p).sum(axis=1), np.ones(3), np.ones(3), PsoConfig(),
                        np.random.default_rng(seed)).box_tlwh
    np.testing.assert_array_equal(run(5), run(5))


def test_box_refinement_recovers_a_shifted_box():
    truth = np.array([120.0, 80.0, 30.0, 70.0])

    def fitness(boxes):  # IoU-like peak at the true box
        return -np.sum(((boxes - truth) / [10, 10, 5, 5]) ** 2, axis=1)

    result = optimise_box(fitness, truth + [12, -9, 2, 3], PsoConfig(iterations=30), np.random.default_rng(1))
    np.testing.assert_allclose(result.box_tlwh, truth, atol=1.0)


def test_config_validation():
    with pytest.raises(ValueError, match="num_particles"):
        PsoConfig(num_particles=1)
    with pytest.raises(ValueError, match="inertia"):
        PsoConfig(inertia=-1.0)

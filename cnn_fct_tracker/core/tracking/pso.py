# SPDX-License-Identifier: Apache-2.0
"""Particle Swarm Optimisation over boxes (the paper's Algorithm 3), vectorised over particles.

Particles are boxes ``[x, y, w, h]`` scattered around a predicted box; each iteration moves them
with inertia ``inertia`` towards their own best (``cognitive``) and the swarm's best (``social``)
and evaluates the fitness of all of them at once. The fitness per iteration is recorded so the
paper's "fitness over iterations" plot can be drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..validation import check_range


@dataclass(frozen=True)
class PsoConfig:
    """Parameters of :func:`optimise_box`.

    Attributes
    ----------
    num_particles : int
        Swarm size N.
    iterations : int
        Iterations M.
    inertia : float
        Velocity inertia w (0.7298 is Clerc's constriction value).
    cognitive, social : float
        Acceleration towards the particle's best (c1) and the swarm's best (c2).
    position_spread : float
        Initial scatter of x and y, as a fraction of box height.
    size_spread : float
        Initial scatter of w and h, as a fraction of the size.
    max_velocity : float
        Velocity clamp, as a fraction of box height per iteration.
    """

    num_particles: int = 30
    iterations: int = 10
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    position_spread: float = 0.25
    size_spread: float = 0.08
    max_velocity: float = 0.2

    def __post_init__(self) -> None:
        # Each size is a loop or an array dimension, per track and frame.
        check_range("PsoConfig", "num_particles", self.num_particles, low=2, high=10_000, integer=True)
        check_range("PsoConfig", "iterations", self.iterations, low=1, high=10_000, integer=True)
        for name in ("inertia", "cognitive", "social", "position_spread", "size_spread", "max_velocity"):
            check_range("PsoConfig", name, getattr(self, name), low=0.0)


@dataclass(frozen=True)
class PsoResult:
    """Best box, its fitness, and the swarm's best fitness after each iteration (M+1 values)."""

    box_tlwh: np.ndarray
    fitness: float
    fitness_history: np.ndarray


def optimise(fitness: Callable[[np.ndarray], np.ndarray], initial: np.ndarray, spread: np.ndarray,
             config: PsoConfig, rng: np.random.Generator, max_velocity: np.ndarray | None = None,
             lower: np.ndarray | None = None) -> PsoResult:
    """Maximise ``fitness`` over D-dimensional points.

    Parameters
    ----------
    fitness : callable (N, D) -> (N,)
    initial : (D,) array; particle 0 starts exactly here, the rest scattered by ``spread``.
    spread : (D,) array, standard deviation of the initial scatter.
    config : PsoConfig
    rng : numpy Generator
    max_velocity : (D,) array, optional velocity clamp.
    lower : (D,) array, optional lower bound on positions (e.g. a minimum box size).
    """
    initial = np.asarray(initial, dtype=np.float64)
    n = config.num_particles
    positions = initial + rng.normal(0.0, 1.0, size=(n, len(initial))) * spread
    positions[0] = initial
    if lower is not None:
        positions = np.maximum(positions, lower)
    velocities = np.zeros_like(positions)
    scores = np.asarray(fitness(positions), dtype=np.float64)
    personal_best, personal_score = positions.copy(), scores.copy()
    best_index = int(np.argmax(scores))
    global_best, global_score = positions[best_index].copy(), float(scores[best_index])
    history = [global_score]
    for _ in range(config.iterations):
        r1 = rng.random(positions.shape)
        r2 = rng.random(positions.shape)
        velocities = (config.inertia * velocities + config.cognitive * r1 * (personal_best - positions)
                      + config.social * r2 * (global_best - positions))
        if max_velocity is not None:
            velocities = np.clip(velocities, -max_velocity, max_velocity)
        positions = positions + velocities
        if lower is not None:
            positions = np.maximum(positions, lower)
        scores = np.asarray(fitness(positions), dtype=np.float64)
        improved = scores > personal_score
        personal_best[improved], personal_score[improved] = positions[improved], scores[improved]
        best_index = int(np.argmax(personal_score))
        if personal_score[best_index] > global_score:
            global_best, global_score = personal_best[best_index].copy(), float(personal_score[best_index])
        history.append(global_score)
    return PsoResult(global_best, global_score, np.asarray(history))


def optimise_box(fitness: Callable[[np.ndarray], np.ndarray], predicted_tlwh: np.ndarray, config: PsoConfig,
                 rng: np.random.Generator) -> PsoResult:
    """PSO over boxes ``[x, y, w, h]`` around ``predicted_tlwh`` (4,); ``fitness`` maps (N, 4) boxes to (N,)."""
    box = np.asarray(predicted_tlwh, dtype=np.float64)
    h = max(box[3], 1.0)
    spread = np.array([config.position_spread * h, config.position_spread * h,
                       config.size_spread * box[2], config.size_spread * box[3]])
    clamp = np.array([config.max_velocity * h] * 2 + [config.max_velocity * h / 4] * 2)
    return optimise(fitness, box, spread, config, rng, max_velocity=clamp, lower=np.array([-np.inf, -np.inf, 2.0, 2.0]))

# SPDX-License-Identifier: Apache-2.0
import cv2
import numpy as np
import pytest

from cnn_fct_tracker.core.tracking.fct import (
    CompressiveAppearance,
    FctConfig,
    MeasurementMatrix,
    NaiveBayes,
    integral_image,
)


def brute_force_features(matrix, grey, box):
    """Compute the same features by explicit loops over rectangles and pixels."""
    x, y, w, h = box
    height, width = grey.shape
    ox, oy = int(np.round(x)), int(np.round(y))
    out = np.zeros(len(matrix.rects))
    for f in range(len(matrix.rects)):
        for (rx, ry, rw, rh), weight in zip(matrix.rects[f], matrix.weights[f]):
            if weight == 0:
                continue
            dx0, dy0 = int(np.round(rx * w)), int(np.round(ry * h))
            dx1 = max(int(np.round((rx + rw) * w)), dx0 + 1)
            dy1 = max(int(np.round((ry + rh) * h)), dy0 + 1)
            x0, x1 = (int(np.clip(ox + d, 0, width)) for d in (dx0, dx1))
            y0, y1 = (int(np.clip(oy + d, 0, height)) for d in (dy0, dy1))
            total = float(grey[y0:y1, x0:x1].astype(np.float64).sum())
            out[f] += weight * total / ((dx1 - dx0) * (dy1 - dy0))
    return out


def test_features_equal_brute_force_rectangle_sums():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(60, 80, 3), dtype=np.uint8)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    matrix = MeasurementMatrix(FctConfig(num_features=20), np.random.default_rng(1))
    boxes = np.array([[5.0, 7.0, 20.0, 30.0], [50.0, 30.0, 40.0, 40.0], [-5.0, -5.0, 15.0, 15.0]])
    same_size = np.array([[5.0, 7.0, 20.0, 30.0], [12.4, 3.6, 20.0, 30.0], [70.0, 50.0, 20.0, 30.0]])
    inside = np.array([[5.0, 7.0, 20.0, 30.0], [12.4, 3.6, 20.0, 30.0], [59.6, 29.5, 20.0, 30.0]])
    for batch in (boxes, same_size, inside):  # mixed sizes, shared offsets clipped, shared offsets all inside
        features = matrix.features(integral_image(image), batch)
        for box, row in zip(batch, features):
            np.testing.assert_allclose(row, brute_force_features(matrix, grey, box), rtol=1e-10, atol=1e-9)


def test_int32_integral_gives_the_float64_features_exactly():
    """The frame's integral is int32 where its sums fit: the same integers, so bit-equal features on either path."""
    rng = np.random.default_rng(4)
    image = rng.integers(0, 256, size=(120, 160, 3), dtype=np.uint8)
    integral = integral_image(image)
    assert integral.dtype == np.int32 and integral[-1, -1] == cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).sum()
    assert integral_image(image.astype(np.float32)).dtype == np.float64  # not uint8: sums need not be integers
    reference = cv2.integral(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), sdepth=cv2.CV_64F)
    matrix = MeasurementMatrix(FctConfig(), np.random.default_rng(5))
    inside = np.tile([30.0, 20.0, 40.0, 80.0], (50, 1)) + np.c_[rng.uniform(-8, 8, (50, 2)), np.zeros((50, 2))]
    resized = inside + np.c_[np.zeros((50, 2)), rng.uniform(-5, 5, (50, 2))]
    for batch in (inside, inside + [100.0, 0.0, 0.0, 0.0], resized):  # inside, clipped, sizes differing
        np.testing.assert_array_equal(matrix.features(integral, batch), matrix.features(reference, batch))


def test_measurement_matrix_is_sparse_with_unit_weights():
    config = FctConfig(num_features=50, min_rects=2, max_rects=3)
    matrix = MeasurementMatrix(config, np.random.default_rng(2))
    counts = (matrix.weights != 0).sum(axis=1)
    assert counts.min() >= 2 and counts.max() <= 3
    for row, count in zip(matrix.weights, counts):
        np.testing.assert_allclose(np.abs(row[row != 0]), 1 / np.sqrt(count))
    assert (matrix.rects[..., 0] + matrix.rects[..., 2] <= 1.0 + 1e-9).all()


def test_naive_bayes_update_follows_the_formula():
    nb = NaiveBayes(2, learning_rate=0.85)
    first_pos = np.array([[1.0, 2.0], [3.0, 4.0]])
    nb.update(first_pos, np.array([[0.0, 0.0], [2.0, 2.0]]))
    np.testing.assert_allclose(nb.mu_pos, [2.0, 3.0])
    np.testing.assert_allclose(nb.sigma_pos, [1.0, 1.0])
    nb.update(np.array([[5.0, 3.0], [7.0, 3.0]]), np.array([[0.0, 0.0], [2.0, 2.0]]))
    lam, mu, sigma, new_mu, new_sigma = 0.85, 2.0, 1.0, 6.0, 1.0
    expected_mu = lam * mu + (1 - lam) * new_mu
    expected_sigma = np.sqrt(lam * sigma ** 2 + (1 - lam) * new_sigma ** 2 + lam * (1 - lam) * (mu - new_mu) ** 2)
    assert nb.mu_pos[0] == pytest.approx(expected_mu)
    assert nb.sigma_pos[0] == pytest.approx(expected_sigma)


def test_search_finds_a_moved_target():
    rng = np.random.default_rng(3)
    background = rng.integers(60, 120, size=(200, 200, 3), dtype=np.uint8)
    target = rng.integers(0, 256, size=(40, 20, 3), dtype=np.uint8)

    def frame_with_target_at(x, y):
        image = background.copy()
        image[y:y + 40, x:x + 20] = target
        return image

    model = CompressiveAppearance(FctConfig(), np.random.default_rng(4))
    model.update(integral_image(frame_with_target_at(80, 80)), np.array([80.0, 80.0, 20.0, 40.0]))
    best, score = model.search(integral_image(frame_with_target_at(93, 72)), np.array([80.0, 80.0, 20.0, 40.0]))
    assert np.abs(best[:2] - [93, 72]).max() <= 2.0
    assert score > model.score(integral_image(frame_with_target_at(93, 72)), np.array([[80.0, 80.0, 20.0, 40.0]]))[0]


def test_config_validation():
    with pytest.raises(ValueError, match="negative_inner_radius"):
        FctConfig(positive_radius=10.0, negative_inner_radius=8.0)


def _matrix_by_the_loop(config, rng):
    """Draw the measurement matrix as the paper's construction reads: feature by feature, rectangle by rectangle."""
    rects, weights = np.zeros((config.num_features, config.max_rects, 4)), np.zeros((config.num_features,
                                                                                      config.max_rects))
    counts = rng.integers(config.min_rects, config.max_rects + 1, size=config.num_features)
    for i, count in enumerate(counts):
        x, y = rng.uniform(0.0, 0.9, size=count), rng.uniform(0.0, 0.9, size=count)
        w, h = rng.uniform(0.05, 1.0, size=count) * (1.0 - x), rng.uniform(0.05, 1.0, size=count) * (1.0 - y)
        rects[i, :count] = np.stack([x, y, np.maximum(w, 0.05), np.maximum(h, 0.05)], axis=1)
        weights[i, :count] = np.where(rng.random(count) < 0.5, -1.0, 1.0) / np.sqrt(count)
    return rects, weights


@pytest.mark.parametrize("num_features, min_rects, max_rects", [(64, 2, 3), (50, 1, 6), (1, 4, 4), (200, 2, 4)])
def test_the_drawn_matrix_is_the_per_feature_loops_bit_for_bit_and_leaves_the_generator_where_it_did(
        num_features, min_rects, max_rects):
    config = FctConfig(num_features=num_features, min_rects=min_rects, max_rects=max_rects)
    for seed in range(40):
        looped, drawn = np.random.default_rng(seed), np.random.default_rng(seed)
        rects, weights = _matrix_by_the_loop(config, looped)
        matrix = MeasurementMatrix(config, drawn)
        assert np.array_equal(matrix.rects, rects) and np.array_equal(matrix.weights, weights)
        assert looped.random() == drawn.random()  # the next draws (negatives, PSO) are the same too

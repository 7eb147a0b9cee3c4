# SPDX-License-Identifier: Apache-2.0
"""Training: the CNN + SVM detectors' training and held-out reports (``cnn-fct train-detector``; torch, sklearn)."""

# SPDX-License-Identifier: Apache-2.0
"""Data: MOTChallenge sequences and results, the synthetic scenes, evaluation, detection metrics and overlays."""

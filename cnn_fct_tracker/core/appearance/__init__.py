# SPDX-License-Identifier: Apache-2.0
"""Appearance of a target for re-identification: ONNX re-ID networks and the CNN embedders (no tracker state)."""

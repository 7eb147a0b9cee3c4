# SPDX-License-Identifier: Apache-2.0
"""Tracking: the tracker's phases over a track table and its stages (Kalman, FCT, PSO, memory, re-ID cues)."""

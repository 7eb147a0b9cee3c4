# SPDX-License-Identifier: Apache-2.0
"""Runtime: what runs the tracker frame by frame for a node or a sequence (admission, timing, health, counters)."""

# SPDX-License-Identifier: Apache-2.0
"""rclpy nodes: thin adapters that parse messages, call the core and publish."""

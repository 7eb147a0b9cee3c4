"""rclpy nodes: thin adapters that parse messages, call the core and publish."""

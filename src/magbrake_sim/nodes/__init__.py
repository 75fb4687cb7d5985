"""ROS 2 nodes of the emulated rig: thin adapters over the physics core.

Importing this package does not import rclpy; :mod:`.topics` (names, type names, QoS
settings as plain values) is importable without ROS, :mod:`.qos` builds the rclpy profiles.
"""

"""Thin rclpy adapters over the core: the only part of apo_ros that imports rclpy."""
